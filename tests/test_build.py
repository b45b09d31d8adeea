"""The build command: repeatable in one process, FMUs carry documentation and requirements."""

import sys
import zipfile

import pytest

from drc_fmu.fmi.build import FMUS, NATIVE, build, embedded_package_name, is_stale

pytestmark = pytest.mark.fmu

PYTHONFMU = [m for m, script in FMUS.items() if script != NATIVE]


def test_two_builds_in_one_process_leave_nothing_stale_behind(tmp_path):
    first = build(PYTHONFMU, out=tmp_path / "one", force=True, quiet=True)
    second = build(PYTHONFMU, out=tmp_path / "two", force=True, quiet=True)   # the first build's temp copies are gone
    assert [p.name for p in first] == [p.name for p in second] == [f"{m}.fmu" for m in PYTHONFMU]
    assert not any(embedded_package_name(m) in sys.modules for m in PYTHONFMU)
    for fmu in second:
        with zipfile.ZipFile(fmu) as z:
            names = set(z.namelist())
            index = z.read("documentation/index.html").decode()
            requirements = z.read("resources/requirements.txt").decode()
        model = fmu.stem
        assert f"resources/{embedded_package_name(model)}/plant/model.py" in names
        assert not any("/fmi/export/" in n for n in names)        # the bridge's C sources are built, not shipped
        # only what the plant needs: no controller, native FMU build or study code
        package = f"resources/{embedded_package_name(model)}/"
        assert not any(n.startswith(package + d) for n in names for d in ("control/", "fmi/native", "fmi/build"))
        assert f"{package}mechanics/fourbar.py" in names and f"{package}fmi/glue.py" in names
        assert "binaries/linux64/FlexibleFourBar.so" in names
        assert "numpy" in requirements and "scipy" in requirements
        assert "Caracciolo" in index and "<td>" in index


def test_up_to_date_fmus_are_not_rebuilt(tmp_path):
    (fmu,) = build(["FlexibleFourBar"], out=tmp_path, force=True, quiet=True)
    stamp = fmu.stat().st_mtime_ns
    from drc_fmu.fmi.build import MODEL_SCRIPTS
    assert not is_stale(fmu, MODEL_SCRIPTS / FMUS["FlexibleFourBar"])
    build(["FlexibleFourBar"], out=tmp_path, quiet=True)
    assert fmu.stat().st_mtime_ns == stamp
