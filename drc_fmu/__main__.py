"""``python -m drc_fmu ...`` is the ``drc-cosim`` command (for an environment whose scripts are not on PATH)."""

from drc_fmu.cli import entry

entry()
