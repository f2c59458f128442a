"""Controller data for one benchmark run: the real design (maglev_lpv.design_controllers) into a
temporary folder, and the FMUs built from it (maglev_lpv.build_fmus)."""

from __future__ import annotations

import io
import logging
from dataclasses import dataclass
from pathlib import Path

from benchmarks.timing import timed


@dataclass
class ControllerData:
    """Folders of one benchmark run: controllers/*.json and fmus/*.fmu, with their build times."""

    root: Path
    controllers: Path
    fmus: Path
    design_s: float
    fmus_s: float
    log: str = ""


def prepare(root: Path, controllers: Path | None = None) -> ControllerData:
    """Design with the paper's settings (unless `controllers` is given: a folder with the
    controller JSON files) and build the FMUs under `root`. The log goes to root/design.log."""
    import maglev_lpv

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    handler = logging.StreamHandler(buf)
    logger = logging.getLogger("maglev_lpv")
    logger.addHandler(handler)
    design_s = 0.0
    try:
        if controllers is None:
            design_s, d = timed(maglev_lpv.design_controllers)
            d.write(root / "design_out")
            controllers = root / "design_out" / "controllers"
        fmus_s, _ = timed(lambda: maglev_lpv.build_fmus(controllers, root / "fmus"))
    finally:
        logger.removeHandler(handler)
    (root / "design.log").write_text(buf.getvalue())
    return ControllerData(root, Path(controllers), root / "fmus", design_s, fmus_s, buf.getvalue())
