"""The docs cannot drift: marked numbers match their records, no history or team-internal labels.

Quick checks (no command runs): every marker in README.md and docs/*.md parses; every marker that
reads a committed record (``docs/data/``) matches it; every record names the command that wrote it.
The markers that read files a README command writes are checked by ``tests/test_readme_commands.py``
after those commands ran. The marker conventions: ``tests/docs_markers.py``.
"""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest

import docs_markers
from docs_markers import (IncludeMarker, TableMarker, ValueMarker, check, check_text, format_like, half_unit,
                          markers, matches, record_command, update_text)

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


def _tracked() -> list[str]:
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return sorted(str(p.relative_to(REPO)) for p in REPO.rglob("*") if p.is_file() and ".git" not in p.parts)
    return sorted(filter(None, out.decode().split("\0")))


# -- markers on committed records ---------------------------------------------------------------------

@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_every_marker_parses_and_every_committed_record_matches(doc):
    found = markers(doc.read_text(encoding="utf-8"), doc.name)  # a malformed marker raises here
    problems = [p for m in found if docs_markers.committed(m) for p in check(m, REPO)]
    assert not problems, "\n".join(problems) + "\n(refresh: python tests/docs_markers.py update " + doc.name + ")"


def test_every_committed_record_names_the_command_that_wrote_it():
    records = [REPO / p for p in _tracked() if p.startswith(docs_markers.DATA + "/") and not p.endswith("README.md")]
    nameless = [str(p.relative_to(REPO)) for p in records if not record_command(p)]
    assert not nameless, (f"records without the command that wrote them (JSON 'command' key, or a first line "
                          f"'<!-- command: ... -->' / '# command: ...'): {', '.join(nameless)}")


# -- no history, no team-internal labels --------------------------------------------------------------

LABELS = re.compile(r"\bH\d{1,2}\b|\b[Ii]ssues? #?\d+|\bW-[A-Z]{3,}\b|\b[Ww]orkstreams?\b")
"""Team-internal labels: helper numbers (``H9``), issue numbers, workstream names."""
HISTORY = re.compile(r"\bfirst version\b|\bv0\.\d|\bversion 0\.\d|\b[Uu]ntil issue\b|\bno longer\b|\bretired\b")
"""History in a doc (what the project used to be): it belongs in CHANGELOG.md."""
TEXT_SUFFIXES = {".py", ".md", ".toml", ".c", ".h", ".txt", ".cfg", ".json", ".yml", ".yaml", ".sh", ".html", ""}
PENDING_LABELS: set[str] = set()
"""Files that still carry a label (the test fails once a file is clean: remove it here then)."""
PENDING_HISTORY: set[str] = set()


def _offenders(pattern: re.Pattern, paths) -> dict[str, list[str]]:
    found = {}
    for name in paths:
        path = REPO / name
        if name == "CHANGELOG.md" or path.suffix not in TEXT_SUFFIXES or not path.is_file():
            continue
        if name in ("tests/test_docs.py",):  # the patterns themselves
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        hits = [f"{name}:{k}: {ln.strip()[:100]}" for k, ln in enumerate(text.splitlines(), 1) if pattern.search(ln)]
        if hits:
            found[name] = hits
    return found


def test_no_team_internal_labels_in_code_comments_or_docs():
    found = _offenders(LABELS, _tracked())
    new = {k: v for k, v in found.items() if k not in PENDING_LABELS}
    assert not new, "team-internal labels (history goes to CHANGELOG.md):\n" + "\n".join(
        h for hits in new.values() for h in hits)
    clean = sorted(PENDING_LABELS - set(found))
    assert not clean, f"clean now, remove from PENDING_LABELS: {', '.join(clean)}"


def test_no_history_in_the_docs():
    docs = [p.relative_to(REPO).as_posix() for p in DOCS]
    found = _offenders(HISTORY, docs)
    new = {k: v for k, v in found.items() if k not in PENDING_HISTORY}
    assert not new, "history in the docs (it goes to CHANGELOG.md):\n" + "\n".join(
        h for hits in new.values() for h in hits)
    clean = sorted(PENDING_HISTORY - set(found))
    assert not clean, f"clean now, remove from PENDING_HISTORY: {', '.join(clean)}"


def test_the_label_patterns_catch_labels_and_spare_words():
    for text in ("fixed by H9", "(issue 10)", "until issue 9", "Issue #17", "W-LOOP's lookup", "the workstream"):
        assert LABELS.search(text), text
    for text in ("H2O", "the Hessian H", "helper function", "core", "an issue with numpy", "h9 = 3"):
        assert not LABELS.search(text), text
    for text in ("the first version's bridge", "v0.1 narrative", "is retired"):
        assert HISTORY.search(text), text


# -- the marker checker itself, on made-up text -------------------------------------------------------

SOURCE_MD = ("# Metrics\n\n| run | peak [µε] | tau [s] |\n|---|---|---|\n| inner | 150.3 | 0.000 |\n"
             "| DRC b | 98.1 (-35 %) | 0.148 |\n\nnotes\n\n| case | x |\n|---|---|\n| one | 1.5 |\n")


@pytest.fixture
def root(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "summary.md").write_text(SOURCE_MD, encoding="utf-8")
    (tmp_path / "out" / "summary.csv").write_text("run,peak_tau,peak_crank\ninner,0.0,0.00015027\ndrc_b,0.14812,"
                                                  "9.81e-05\n", encoding="utf-8")
    (tmp_path / "out" / "r.json").write_text(json.dumps({"command": "x --y", "runs": {"b": {"tau": 0.1481}},
                                                         "list": [1.0, 2.25],
                                                         "rows": [{"rank": "1", "test": "t_a", "s": "94"},
                                                                  {"rank": "2", "test": "t_b", "s": "9"}]}),
                                             encoding="utf-8")
    (tmp_path / "out" / "eig.md").write_text("<!-- command: drc-cosim eigen -->\n| a | b |\n|---|---|\n| 1 | 2 |\n",
                                             encoding="utf-8")
    return tmp_path


def test_table_marker_checks_rows_columns_and_digits(root):
    good = "<!-- check: out/summary.md -->\n\n| run | tau [s] | peak [µε] |\n|---|---|---|\n| DRC b | 0.148 | 98.1 (-35 %) |\n"
    assert check_text(good, "d.md", root) == []
    assert check_text("<!-- check: out/summary.md#2 -->\n| case | x |\n|---|---|\n| one | 1.6 |\n", "d.md", root)
    assert check_text("<!-- check: out/summary.md#2 -->\n| case | x |\n|---|---|\n| one | 1.5 |\n", "d.md", root) == []
    for bad in ("| run | tau [s] |\n|---|---|\n| DRC b | 0.149 |", "| run | tau [ms] |\n|---|---|\n| DRC b | 148 |",
                "| run | tau [s] |\n|---|---|\n| DRC c | 0.148 |"):
        (problem,) = check_text("<!-- check: out/summary.md -->\n" + bad + "\n", "d.md", root)
        assert problem.startswith("d.md:1")
    csv_table = "<!-- check: out/summary.csv -->\n| run | peak_tau |\n|---|---|\n| drc_b | 0.148 |\n"
    assert check_text(csv_table, "d.md", root) == []
    # a JSON list of rows: the keys are the header (a run record's "slowest tests" table)
    json_table = "<!-- check: out/r.json#rows -->\n| rank | test | s |\n|---|---|---|\n| 1 | t_a | 94 |\n| 2 | t_b | 9 |\n"
    assert check_text(json_table, "d.md", root) == []
    (problem,) = check_text(json_table.replace("t_b", "t_c"), "d.md", root)
    assert "2 / test" in problem
    (problem,) = check_text(json_table.replace("#rows", "#runs"), "d.md", root)
    assert "not a list of rows" in problem


def test_value_marker_reads_csv_markdown_and_json_with_scale(root):
    text = ("tau <!-- value: out/summary.csv drc_b peak_tau -->0.148 s, peak <!-- value: out/summary.csv drc_b "
            "peak_crank scale=1e6 -->98.1 µε, <!-- value: out/summary.md \"DRC b\" \"tau [s]\" -->0.148, "
            "<!-- value: out/r.json runs.b.tau -->0.148 and <!-- value: out/r.json list.1 --> 2.2, "
            "<!-- value: out/summary.md \"DRC b\" \"peak [µε]\" number=2 -->-35 %\n")
    found = markers(text, "d.md")
    assert [type(m) for m in found] == [ValueMarker] * 6 and found[4].shown == "2.2" and found[5].number == 2
    assert check_text(text, "d.md", root) == []
    assert check_text(text.replace("0.148 s", "0.150 s"), "d.md", root)[0].startswith("d.md:1: doc 0.150")
    assert "no runs.c" in check_text("<!-- value: out/r.json runs.c.tau -->1\n", "d.md", root)[0]
    assert "does not exist" in check_text("<!-- value: out/none.json a -->1\n", "d.md", root)[0]
    with pytest.raises(ValueError, match="followed by a number"):
        markers("tau <!-- value: out/r.json runs.b.tau --> s\n", "d.md")


def test_include_marker_compares_the_whole_text(root):
    text = "before\n<!-- include: out/eig.md -->\n| a | b |\n|---|---|\n| 1 | 2 |\n<!-- end include -->\nafter\n"
    (inc,) = markers(text, "d.md")
    assert isinstance(inc, IncludeMarker) and check(inc, root) == []
    assert check_text(text.replace("| 1 | 2 |", "| 1 | 3 |"), "d.md", root)
    fenced = "<!-- include: out/eig.md -->\n```text\n| a | b |\n|---|---|\n| 1 | 2 |\n```\n<!-- end include -->\n"
    assert check_text(fenced, "d.md", root) == []
    new, _ = update_text(fenced.replace("| 1 | 2 |", "| 9 |"), "d.md", root)
    assert new == fenced
    text2 = "<!-- include: out/summary.md#2 -->\n| case | x |\n|---|---|\n| one | 1.5 |\n<!-- end include -->\n"
    assert check_text(text2, "d.md", root) == []
    with pytest.raises(ValueError, match="end include"):
        markers("<!-- include: out/eig.md -->\n| a |\n", "d.md")


def test_markers_inside_code_blocks_are_text():
    assert markers("```text\n<!-- value: x.json a -->\n<!-- check: x.md -->\n```\n", "d.md") == []


def test_update_rewrites_numbers_with_the_digits_shown(root):
    text = ("tau <!-- value: out/summary.csv drc_b peak_tau -->0.100 s\n\n<!-- check: out/summary.md -->\n"
            "| run | tau [s] |\n|---|---|\n| DRC b | 0.2 |\n\n<!-- include: out/eig.md -->\nold\n<!-- end include -->\n")
    new, problems = update_text(text, "d.md", root)
    assert problems == []
    assert "tau <!-- value: out/summary.csv drc_b peak_tau -->0.148 s" in new
    assert "| DRC b | 0.148 |" in new and "| 1 | 2 |" in new and "old" not in new
    assert check_text(new, "d.md", root) == []
    assert isinstance(markers(new, "d.md")[1], TableMarker)


def test_digits_printed():
    assert matches("0.345", "0.34484") and not matches("0.345", "0.3456")
    assert matches("98.0 (-35 %)", "98.02 (-34.8 %)") and not matches("98.0 (-35 %)", "98.0 (-36 %)")
    assert not matches("peak 1.0 s", "peak 1.0 ms")
    assert half_unit("1.5e-3") == pytest.approx(5e-5) and half_unit("120") == 0.5
    assert format_like("0.148", 0.15123) == "0.151" and format_like("+29", 28.6) == "+29"
    assert format_like("1.5e-3", 0.00162) == "1.6e-3" and format_like("-35", -34.6) == "-35"


def test_record_command(root):
    assert record_command(root / "out" / "r.json") == "x --y"
    assert record_command(root / "out" / "eig.md") == "drc-cosim eigen"
    assert record_command(root / "out" / "summary.md") is None
