"""The shared C build rule (`drc_fmu.native`): content-hashed names, per-user cache, nothing beside the sources."""

from __future__ import annotations

import ctypes

import pytest

from drc_fmu import native

SOURCE = "double twice(double x) { return 2.0 * x; }\n"


@pytest.fixture()
def tree(tmp_path, monkeypatch):
    src = tmp_path / "src"
    src.mkdir()
    (src / "twice.c").write_text(SOURCE)
    cache = tmp_path / "cache"
    monkeypatch.setenv(native.CACHE_ENV, str(cache))
    return src, cache


def _twice(lib):
    fn = lib.twice
    fn.argtypes, fn.restype = [ctypes.c_double], ctypes.c_double
    return fn


def test_compiles_once_into_the_cache_and_never_beside_the_sources(tree):
    src, cache = tree
    sources = [src / "twice.c"]
    lines = []
    lib = native.load("twice", sources, reporter=lines.append)
    assert _twice(lib)(1.25) == 2.5
    built = cache / native.library_filename("twice", sources)
    assert built.is_file() and len(lines) == 1 and built.name in lines[0]
    assert sorted(p.name for p in src.iterdir()) == ["twice.c"]
    stamp = built.stat().st_mtime_ns
    native.load("twice", sources, reporter=lines.append)
    assert built.stat().st_mtime_ns == stamp and len(lines) == 1   # found, not rebuilt
    assert not [p for p in cache.iterdir() if p.name.startswith(".")]  # no temporary left behind


def test_an_edited_source_gets_another_name(tree):
    src, _ = tree
    sources = [src / "twice.c"]
    before = native.library_filename("twice", sources)
    (src / "twice.c").write_text((src / "twice.c").read_text() + "/* edited */\n")
    assert native.library_filename("twice", sources) != before
    assert native.library_filename("twice", sources, flags=("-DX=1",)) != native.library_filename("twice", sources)


def test_a_prebuilt_copy_in_a_search_folder_is_used_first(tree, tmp_path):
    src, cache = tree
    sources = [src / "twice.c"]
    shipped = tmp_path / "shipped"
    path = native.compile_library("twice", sources, shipped)
    lib = native.load("twice", sources, search=[shipped])
    assert _twice(lib)(3.0) == 6.0
    assert not cache.exists()
    assert path.parent == shipped


def test_a_compile_error_names_the_command_and_the_message(tree):
    src, cache = tree
    (src / "broken.c").write_text("double broken(double x) { return x +; }\n")
    with pytest.raises(native.NativeBuildError, match=r"(?s)compiling broken failed .*broken\.c.*error"):
        native.load("broken", [src / "broken.c"])
    assert not cache.exists() or not list(cache.iterdir())   # no half-written library left


def test_no_compiler_is_a_clear_error(tree, monkeypatch):
    src, _ = tree
    monkeypatch.setenv("CC", "")
    monkeypatch.setattr(native.shutil, "which", lambda name: None)
    with pytest.raises(native.NativeBuildError, match="no C compiler found"):
        native.compile_library("twice", [src / "twice.c"], src.parent / "out")
