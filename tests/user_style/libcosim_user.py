"""A libcosimpy user's script, as one writes it: both FMUs in an execution, run, end of script.

    python tests/user_style/libcosim_user.py DelayedReferenceControl.fmu FlexibleFourBar.fmu [STOP]

The execution, slaves and observer are module globals and nothing is destroyed by hand, so
libcosimpy's ``__del__`` methods free the FMU instances while the interpreter shuts down (its
module teardown, after ``Py_IsInitialized()`` turned false): the plant FMU is then freed by a host
whose Python is being finalized. libcosim's log level is INFO, so any message an FMU logs there
reaches stderr; the script says on stderr when the execution was destroyed. Nothing of this
project is imported. ``tests/test_plant_fmu.py`` runs it and checks the exit code and that no
"fatal" or "error" shows on stdout or stderr.
"""

import os
import sys

from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave

DRC, PLANT = sys.argv[1], sys.argv[2]
STOP = float(sys.argv[3]) if len(sys.argv) > 3 else 0.3
STEP_NS = 1_000_000  # 1 ms

log_output_level(CosimLogLevel.INFO)


# Evidence that the run tests what it claims: libcosimpy's CosimExecution.__del__ (it destroys the
# execution, which frees the FMU instances) wrapped to say on stderr when it ran and whether the
# interpreter was shutting down. The wrapper is compiled apart from this module (no reference from
# the class back to these globals, which would keep the execution alive past shutdown; an audit hook
# changes shutdown too: with one, nothing is freed at all).
WITNESS = """
def __del__(self):
    write(2, b"execution destroyed at interpreter shutdown: " if finalizing() else b"execution destroyed: ")
    destroy(self)
    write(2, b"done\\n")
"""
_namespace = {"write": os.write, "finalizing": sys.is_finalizing, "destroy": CosimExecution.__del__}
exec(WITNESS, _namespace)
CosimExecution.__del__ = _namespace.pop("__del__")
del _namespace

execution = CosimExecution.from_step_size(step_size=STEP_NS)
drc = execution.add_local_slave(local_slave=CosimLocalSlave(fmu_path=DRC, instance_name="DRC"))
plant = execution.add_local_slave(local_slave=CosimLocalSlave(fmu_path=PLANT, instance_name="plant"))
ref = {(i, v.name.decode()): v.reference for i in (drc, plant) for v in execution.slave_variables(i)}

for src, dst in [((drc, "q_ref"), (plant, "q_ref")), ((plant, "q"), (drc, "q")),
                 ((plant, "strain_crank"), (drc, "strain_crank")),
                 ((plant, "strain_follower"), (drc, "strain_follower"))]:
    if (src[0], src[1]) in ref and (dst[0], dst[1]) in ref:
        execution.connect_real_variables(src[0], ref[src], dst[0], ref[dst])

observer = CosimObserver.create_last_value()
execution.add_observer(observer=observer)
assert execution.simulate_until(target_time=int(STOP * 1e9)), execution.status()

q = observer.last_real_values(slave_index=plant, variable_references=[ref[(plant, "q")]])[0]
print(f"t = {execution.status().current_time / 1e9:g} s, plant.q = {q:.6f} rad")
# end of script: the interpreter frees `execution` (and the FMU instances) while it shuts down
