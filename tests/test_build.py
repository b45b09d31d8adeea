"""The one builder: repeatable in one process, content-hash staleness, the plant's embedded package."""

import os
import sys
import zipfile

import pytest

from drc_fmu.fmi.build import FMUS, BuildError, build, built_guid, default_fmu_dir, package_files

pytestmark = pytest.mark.fmu

PYTHON_FMUS = [m for m, source in FMUS.items() if source != "native"]


def test_two_builds_in_one_process_leave_nothing_stale_behind(tmp_path):
    # an FMU run in this process by an earlier test (the suite's order) may have loaded one already
    loaded = {k for k in sys.modules if k.startswith("drc_fmu_")}
    first = build(tmp_path / "one", force=True, only=PYTHON_FMUS)
    second = build(tmp_path / "two", force=True, only=PYTHON_FMUS)
    assert [p.name for p in first] == [p.name for p in second] == [f"{m}.fmu" for m in PYTHON_FMUS]
    assert built_guid(first[0]) == built_guid(second[0])          # same content, same GUID
    assert {k for k in sys.modules if k.startswith("drc_fmu_")} == loaded  # the build imports no embedded copy
    with zipfile.ZipFile(second[0]) as z:
        names = set(z.namelist())
        index = z.read("documentation/index.html").decode()
        requirements = z.read("resources/requirements.txt").decode()
        module = z.read("resources/slavemodule.txt").decode().strip()
        copy = {n: z.read(n) for n in names if n.endswith(".py")}
    package = module.split(".")[0]
    assert package.startswith("drc_fmu_") and module.endswith(".fmi.models.flexible_four_bar")
    assert f"resources/{package}/plant/model.py" in names and f"resources/{package}/fmi/glue.py" in names
    # only what the plant imports: no controller, DRC build, study or CLI code
    assert not any(n.startswith(f"resources/{package}/" + d) for n in names
                   for d in ("control/", "study/", "paper/", "cli.py", "fmi/build.py", "fmi/native_build.py"))
    # copied unchanged: the package's own bytes, no import rewriting
    from drc_fmu.fmi import build as builder
    assert copy[f"resources/{package}/plant/model.py"] == (builder.PACKAGE_DIR / "plant" / "model.py").read_bytes()
    assert "binaries/linux64/FlexibleFourBar.so" in names and not any(n.startswith("binaries/win64") for n in names)
    # the only C in resources is the compiled plant step's source, beside its prebuilt library
    assert {n for n in names if n.endswith(".c")} == {f"resources/{package}/plant/native/plant_step.c"}
    assert any(n.startswith(f"resources/{package}/plant/drc_plant-") and n.endswith(".so") for n in names)
    assert "numpy" in requirements and "scipy" in requirements
    # every module with bytecode for this interpreter that Python accepts by its source's hash (an extraction
    # does not keep file times): flags 0b11 = hash-based and checked, then the hash of the source's bytes
    import importlib.util
    with zipfile.ZipFile(second[0]) as z:
        for name, source in copy.items():
            cached = z.read(importlib.util.cache_from_source(name))
            assert cached[:4] == importlib.util.MAGIC_NUMBER, name
            assert int.from_bytes(cached[4:8], "little") == 0b11, name
            assert cached[8:16] == importlib.util.source_hash(source), name
    assert "Caracciolo" in index and "<td>" in index and "Linux" in index


def test_up_to_date_fmus_are_not_rebuilt_and_a_content_change_is_seen(tmp_path, monkeypatch, fmu_dir):
    """The session's build of the plant FMU (conftest ``fmu_dir``: ``build(force=True)`` of the same sources),
    copied into a folder of its own, is up to date there; the copy saves a third build of the plant (the test
    above builds it twice), and what "up to date" is checked against is the FMU's content, not its folder."""
    import shutil

    fmu = tmp_path / "FlexibleFourBar.fmu"
    shutil.copy2(fmu_dir / fmu.name, fmu)
    stamp, guid = fmu.stat().st_mtime_ns, built_guid(fmu)
    os.utime(fmu, (1, 1))                      # an old file time: content, not time, decides
    build(tmp_path, only=["FlexibleFourBar"])
    assert fmu.stat().st_mtime_ns != stamp and fmu.stat().st_mtime == 1
    from drc_fmu.fmi import build as builder
    # a different embedded file content -> another GUID -> rebuilt
    monkeypatch.setattr(builder, "package_files", lambda *a, **k: package_files(*a, **k)[:-1])
    build(tmp_path, only=["FlexibleFourBar"])
    assert built_guid(fmu) != guid and fmu.stat().st_mtime != 1


def test_a_module_that_imports_the_package_absolutely_is_refused(tmp_path, monkeypatch):
    from drc_fmu.fmi import build as builder
    pkg = tmp_path / "drc_fmu"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "m.py").write_text("import os\nfrom drc_fmu.sub import other\n")
    monkeypatch.setattr(builder, "PACKAGE_DIR", pkg)
    with pytest.raises(BuildError, match=r"m.py:2: 'import drc_fmu.sub' is absolute"):
        package_files("drc_fmu.sub.m")


def test_default_fmu_dir_is_the_working_folders_fmus_or_the_environment(tmp_path, monkeypatch):
    monkeypatch.delenv("DRC_COSIM_FMU_DIR", raising=False)
    monkeypatch.chdir(tmp_path)
    assert default_fmu_dir() == tmp_path / "fmus"
    monkeypatch.setenv("DRC_COSIM_FMU_DIR", str(tmp_path / "elsewhere"))
    assert default_fmu_dir() == tmp_path / "elsewhere"
