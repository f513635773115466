"""``cosim sweep``: one experiment over a grid of overrides and seeds, each variant in its
own process, with one table and one plot of them all.

A sweep file names a ``base`` experiment and what to vary by the ``--set`` dotted paths:

```yaml
name: period_sweep                 # optional (default: the file's stem)
base: ../single_hop_fixed.yaml     # relative to this file
set: {duration: 30, trace.level: "off"}            # optional: applied to every variant
grid: {loops.0.sampling.period: [0.01, 0.02]}      # cartesian product ...
variants: [{network.delay: 0.0}, {network.delay: 0.01}]   # ... crossed with this list
seeds: [1, 2, 3]                   # optional: crossed with the rest
plot: {x: loops.0.sampling.period, y: tracking_error}
```

Every variant is validated by :func:`cosim.scenario.loading.load_experiment` before anything
runs. Each runs :func:`cosim.run.run_experiment` into ``OUT/vNNN-<overrides>/`` and leaves
``variant.json`` (its overrides, the resolved experiment, the ncs-cosim version, the sha256
of each FMU file it loads, status, error, wall time) beside the run's files; a variant whose
directory holds a completed run of the same resolved experiment, version and FMU contents
is skipped, so an interrupted sweep resumes where it stopped, and one of which any changed
runs again (and the sweep says what changed). Variants run on a local process pool or on a
Dask ``distributed`` cluster (whose workers must see ``OUT`` at the same path and run one
thread each: a variant changes its process's working directory and locale). At the end
``sweep.csv``, ``sweep.md`` (one row per variant and loop) and ``sweep.png`` are written,
each replaced whole.

SIGINT (Ctrl-C) and SIGTERM alike cancel the variants not started, stop the running ones
between two grants (each directory a whole run saying ``interrupted``), await them and
write the table: :attr:`SweepResult.interrupted`, exit code 130 from ``cosim sweep``.
"""

from cosim.sweep.execute import run_sweep, run_variant
from cosim.sweep.outputs import plot_sweep, table_rows, write_outputs
from cosim.sweep.spec import METRICS, VARIANT_FILE, Sweep, SweepFile, SweepResult, Variant, load_sweep

__all__ = ["run_sweep", "run_variant", "load_sweep", "write_outputs", "table_rows", "plot_sweep", "Sweep", "SweepFile",
           "SweepResult", "Variant", "METRICS", "VARIANT_FILE"]
