import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))  # tests import helpers


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """Both FMUs freshly built once per test session into a temporary folder."""
    from drc_fmu.fmi.build import MODEL_SCRIPTS, FMUS, build

    out = tmp_path_factory.mktemp("fmus")
    names = [name for name, script in FMUS.items() if (MODEL_SCRIPTS / script).exists()]
    build(names, out=out, force=True, quiet=True)
    return out
