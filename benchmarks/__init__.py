"""Benchmarks of maglev-lpv: synthesis, co-simulation and the main job, on demand.

Run from the repository root (nothing to install beyond the project's dependencies):

    python -m benchmarks            # everything, about 13 min on the 2-core box
    python -m benchmarks --quick    # small repeat counts, about 4 min
    python -m benchmarks --only synthesis,cosim --out /tmp/results.json

It designs the controllers once (maglev_lpv.design_controllers into a temporary folder), builds
the FMUs (maglev_lpv.build_fmus), then measures
- the targets where users iterate (benchmarks.targets, first in the table), each against its
  baseline (the code path that runs one step after the other in one process) timed alternately
  in the same run: `maglev-lpv design` (≤ 5 s, the certificate ≤ 1.05 γ), `maglev-lpv paper`
  with pythonfmu (≤ 45 s) and native FMUs (≤ 20 s) with identical controllers, metrics and
  step-sensitivity table, and the native 10 ms LPV ramp through `maglev-lpv simulate` (RTF
  beyond process start ≥ 2000) with the split of that time; `--paper-repeats` for the paper job
  (each repeat runs it four times: two kinds, new and baseline);
- synthesis (benchmarks.synthesis): LTI LMIs vs slycot hinfsyn (time and γ ratios), LPV synthesis
  for 5, 10, 20, 40, 80 grid points and ν = 0.1, 1 °/s, and the split of the paper's design
  (20 points, ν = 0.1 °/s) plus certificate into stages and layers (build, cvxpy
  canonicalization, Clarabel, unpack, verification) against the 5 s target;
- co-simulation (benchmarks.cosimulation): the 600 s ramp at 10 ms per controller through the
  FMUs (wall time, RTF, target ≥ 500 for LPV), against cosim.inprocess (target: FMU path within
  3×), fmpy.simulate_fmu and fmpy.ssp.simulate_ssp, and a cProfile split per step into master,
  FMI calls and slave code;
- pythonfmu per step (benchmarks.pystep): µs per communication step of every controller kind
  through the pythonfmu FMUs of this fmu_src/runtime against those of a baseline runtime (git
  revision `--pystep-baseline`, default the runtime before the per-step work), built from the
  same controllers and run alternately in one process, with their ratio and whether the
  trajectories are identical bit for bit;
- campaigns (benchmarks.campaign): the paper campaign's 600 s ramps on Dask with 1 and 2 local
  worker processes (runs/s and their ratio, target ≥ 1.8) and the Dask overhead per run against
  a plain loop in one process (target < 10 % of a run);
- native FMUs (benchmarks.native): the LPV ramp through the fmpy master with native vs
  pythonfmu FMUs (ratio in the same run, target RTF ≥ 2000), the native per-step split (master,
  FMI call overhead, FMU code) and the ecos command line's marginal cost per step (target
  stepping RTF ≥ 20 000);
- the main job (benchmarks.mainjob): `maglev-lpv paper` end to end with its stages.
Every figure is a median over repeated runs with its spread; every comparison is a ratio of runs
made alternately in the same process. Results go to benchmarks/results.json (or --out) and a
Markdown table is printed (and stored in results.json as table_markdown).
"""
