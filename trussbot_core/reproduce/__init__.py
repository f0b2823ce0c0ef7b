"""``trussbot reproduce``: every claim of the paper, computed and judged, in one run.

claims.py is the registry (one entry per claim: where the paper makes it, its value, the
verdict criterion, which computation gives ours); computations.py the runs behind them (full
or quick budget); runner.py runs them with a progress bar over the claims; writers.py writes
results.json, report.md and a self-contained report.html; cli.py the subcommand.
"""
