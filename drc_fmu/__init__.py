"""drc_fmu: Delayed Reference Control of flexible mechanisms, and the paper's flexible four-bar.

The maths is plain Python that imports nothing from FMI: ``mechanics`` (beam elements, kinematics,
the ERLS four-bar model), ``plant`` (plant, servo, integrators), ``control`` (motion laws, the DRC
law in Python and its C twin in ``control/native``, gain design, presets, shapers, planners) and
``params`` (every parameter declared once). ``fmi`` builds the two FMUs from them, ``paper`` is
the paper's experiment, ``study`` the comparison study and ``cli`` the ``drc-cosim`` command.
The co-simulation library the FMUs run in is the separate package ``drc_cosim``.
"""



def __getattr__(name: str):
    # the version is looked up when asked for: importlib.metadata costs ~0.1 s CPU at import, paid by
    # every process that imports the package (an FMU instance, each CLI run) and almost none asks
    if name == "__version__":
        from importlib import metadata

        try:
            return metadata.version("drc-cosim")
        except metadata.PackageNotFoundError:  # a source tree on sys.path without an install
            return "0+unknown"
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
