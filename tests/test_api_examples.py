"""The API's examples (numpydoc, in maglev_lpv/__init__.py and maglev_lpv/api.py) run as doctests.

The package's example designs the paper's controllers and builds their FMUs (the one full
design of this file); every function's example continues in a copy of its namespace (``m``,
``d``, ``fmus``), all in one scratch folder. One test, so that pytest-xdist never splits them
over two workers that would each design again.
"""

from __future__ import annotations

import contextlib
import doctest
import inspect
import io

import pytest

import maglev_lpv
from maglev_lpv import api


def run(test: doctest.DocTest, globs: dict) -> dict:
    """Run one docstring's examples in `globs`; its namespace afterwards (fails with the report)."""
    test.globs = globs
    report = io.StringIO()
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    result = runner.run(test, out=report.write, clear_globs=False)
    assert result.attempted > 0 and result.failed == 0, report.getvalue()
    return test.globs


@pytest.mark.slow
def test_api_examples(tmp_path):
    finder = doctest.DocTestFinder()
    (package,) = finder.find(maglev_lpv)
    functions = {t.name.removeprefix("maglev_lpv.api."): t for t in finder.find(api) if t.examples}
    public = {
        name
        for name, f in inspect.getmembers(api, inspect.isfunction)
        if not name.startswith("_") and f.__module__ == api.__name__
    }
    assert public <= functions.keys() and set(maglev_lpv.__all__) >= public
    skipped = [
        t.name
        for t in (package, *functions.values())
        for e in t.examples
        if e.options.get(doctest.OPTIONFLAGS_BY_NAME["SKIP"])
    ]
    assert not skipped
    with contextlib.chdir(tmp_path):
        namespace = run(package, {})
        assert {"m", "d", "fmus"} <= namespace.keys()
        for name in sorted(functions):  # build_fmus's example rebuilds the same files
            run(functions[name], dict(namespace))
