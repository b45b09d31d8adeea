"""drc-cosim: Delayed Reference Control of a flexible four-bar linkage.

The maths lives in plain modules (`fem`, `kinematics`, `fourbar`, `servo`,
`integrators`, `plant`, `motion`, `drc`, `design`) that import nothing from
FMI; `fmi_glue` is the one module that knows pythonfmu.
"""

__version__ = "0.1.0"
