"""drc_fmu: Delayed Reference Control of flexible mechanisms, and the paper's flexible four-bar.

The maths is plain Python that imports nothing from FMI: ``mechanics`` (beam elements, kinematics,
the ERLS four-bar model), ``plant`` (plant, servo, integrators), ``control`` (motion laws, the DRC
law in Python and its C twin in ``control/native``, gain design, presets, shapers, planners) and
``params`` (every parameter declared once). ``fmi`` builds the two FMUs from them, ``paper`` is
the paper's experiment, ``study`` the comparison study and ``cli`` the ``drc-cosim`` command.
The co-simulation library the FMUs run in is the separate package ``drc_cosim``.
"""

from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("drc-cosim")
except _metadata.PackageNotFoundError:  # a source tree on sys.path without an install
    __version__ = "0+unknown"
