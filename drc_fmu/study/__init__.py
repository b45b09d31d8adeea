"""The comparison study: feedback methods against the open-loop alternatives, under model error, held out.

Modules: `conditions` (what the plant and sensors are, as data for every master), `methods` (what
drives the servo), `shaping` (robust shapers over the mode band), `runner` (one closed-loop run and
its metrics), `residual` (RMS, peak and decay rate over a window), `floor` (the quasi-static peak
floor), `sweep` (many runs on Dask, resumable), `design` (the studies, in two stages), `analysis`
(time matching, held-out selection, the goal's figures), `userfile` (a user's study file),
`figures`, `compare` and `tune` (the library of ``drc-cosim compare`` / ``drc-cosim tune``).
docs/comparison.md explains the choices.
"""
