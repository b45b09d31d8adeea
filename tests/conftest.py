import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))  # tests import helpers


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """Every FMU the project registers (drc_fmu.fmi.build.FMUS), freshly built once per test session.

    A registered FMU that cannot be built (its script renamed, a build error) fails every test
    that needs an FMU, with the reason: nothing the project builds is ever skipped for being missing.
    """
    from drc_fmu.fmi.build import FMUS, build

    out = tmp_path_factory.mktemp("fmus")
    try:
        built = build(list(FMUS), out=out, force=True, quiet=True)
    except Exception as exc:
        pytest.fail(f"building the FMUs {', '.join(FMUS)} failed: {type(exc).__name__}: {exc}", pytrace=True)
    missing = [name for name in FMUS if not (out / f"{name}.fmu").is_file()]
    assert not missing, f"the build reported {built} but did not write {', '.join(missing)} into {out}"
    return out


@pytest.fixture(scope="session")
def export_cache(fmu_dir) -> Path:
    """Folder of the compiled export library (drc_fmu.fmi.export) that building `fmu_dir` filled.

    Tests that build their own pythonfmu FMUs (`drc_fmu.fmi.build.build_pythonfmu`) pass it as
    ``cache``, so the library (about 1 s of cc) is compiled once per session.
    """
    return fmu_dir / ".build"
