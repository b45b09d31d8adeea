"""The comparison study (issue 11): DRC against the open-loop alternatives, under model error.

Modules: `conditions` (what the plant and sensors are), `methods` (what drives the servo),
`runner` (one closed-loop run and its metrics), `sweep` (many runs on Dask, resumable),
`analysis` (time matching, Pareto fronts, the goal), `figures`, `compare` and `tune` (the
``drc-cosim compare`` / ``drc-cosim tune`` commands). docs/comparison.md explains the choices.
"""
