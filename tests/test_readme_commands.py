"""README.md cannot drift: every command in it runs, writes what it says and prints what it shows.

The test is driven by the README's content; the README follows these conventions:

1. **Commands**: every line of a fenced ```` ```bash ```` block is a command (a trailing ``\\``
   continues it; lines starting with ``#`` are comments). Commands run in README order, with bash,
   in a temporary copy of the working tree (tracked and untracked files, not ignored ones) with
   ``PYTHONPATH`` on that copy and the FMUs built there first (``drc-cosim build``), so
   ``fmus/...`` paths resolve as in a fresh checkout. Each must exit 0 within :data:`TIMEOUT`.
   The parts of an ``&&`` chain run one after the other; a part matching :data:`SUBSTITUTIONS`
   is replaced by what the table says, with the reason stated there.
2. **Files written**: the value of ``-o``, ``--out``, ``--output`` or ``--output-file`` of a
   command, and every path in a comment ``# writes: PATH, PATH`` (globs allowed; on the command's
   own line or the comment line right after it), must exist (non-empty) after the command ran.
3. **Expected output**: a fenced block after a bash block (prose between is fine, no other
   block) whose info string is ``LANG file=PATH`` is an excerpt of file PATH as that bash block
   wrote it: its first line must equal the file's header line, and every other line must equal
   the file's row with the same first value, each number to the digits printed. Info string
   ``LANG stdout``: every non-blank line must appear in the block's standard output, numbers to
   the digits printed. A block with any other info string is not checked; every block has an
   info string (an untagged block is refused: it is most likely an output nobody checks).
4. **Files shown**: a ```` ```toml ```` block whose first line is ``# PATH`` of a file in the
   repository must parse to the same table as that file.
5. **Python**: a ```` ```python ```` block runs as a script (``python3 -``) in the working copy;
   ``python norun`` in the info string exempts it.
6. **Numbers from runs**: the markers of ``tests/docs_markers.py`` (``<!-- check: PATH -->`` before a
   table, ``<!-- value: PATH KEY -->`` before a number, ``<!-- include: PATH -->`` blocks), in README.md
   and in every docs/*.md, are checked after all README commands ran, against the files they wrote
   (e.g. ``results/paper/summary.md``). Markers on committed records (``docs/data/``) are checked by
   ``tests/test_docs.py`` in the quick subset.

The file is longer than the project's ~400 lines on purpose: the conventions, the checker that
implements them and the checker's own tests (at the end, no commands run) belong in one place.

"To the digits printed": a number shown with d decimals matches a value within half a unit of
its last digit (``0.345`` matches 0.34484; ``-35`` in ``(-35 %)`` matches -35.4).
"""

from __future__ import annotations

import csv
import fnmatch
import glob
import os
import re
import shlex
import shutil
import subprocess
import sys
import tomllib
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import pytest

import docs_markers
from docs_markers import half_unit, matches
from helpers import README_COMPARE, README_PAPER

REPO = Path(__file__).resolve().parents[1]
README = Path(os.environ.get("DRC_README", REPO / "README.md"))
"""The README checked; ``DRC_README=draft.md pytest tests/test_readme_commands.py`` checks a draft."""
TIMEOUT = 600.0
"""Seconds one command may take (``drc-cosim paper`` takes about 10 s here)."""


# -- substitutions: what the test runs instead of a README command, and why -----------------------

def _check_install(args: str, cwd: Path, env: dict) -> list[str]:
    """Instead of ``pip install [-e] '.[extras]'``: every requirement it names is already installed.

    Installing would change the environment the rest of the suite runs in, and CI ran exactly this
    install before the tests; what can drift is ``pyproject.toml`` against the environment.
    """
    from packaging.requirements import Requirement

    target = next((a for a in shlex.split(args) if a.startswith(".")), None)
    if target is None:
        return [f"pip install {args}: no local project ('.' or '.[extras]') to check"]
    extras = re.findall(r"[\w-]+", target[target.index("[") + 1:target.index("]")]) if "[" in target else []
    project = tomllib.loads((cwd / target.split("[")[0] / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    problems = []
    optional = project.get("optional-dependencies", {})
    for extra in extras:
        if extra not in optional:
            problems.append(f"extra [{extra}] is not in pyproject.toml (has: {', '.join(optional)})")
    for text in [*project.get("dependencies", []), *(r for e in extras for r in optional.get(e, []))]:
        req = Requirement(text)
        try:
            version = metadata.version(req.name)
        except metadata.PackageNotFoundError:
            problems.append(f"{req} is not installed")
            continue
        if req.specifier and not req.specifier.contains(version, prereleases=True):
            problems.append(f"{req}: installed {version}")
    try:
        metadata.version(project["name"])
    except metadata.PackageNotFoundError:
        problems.append(f"{project['name']} itself is not installed")
    return problems


def _shared_run(command: str, shared: str, env: dict, cwd: Path) -> str | None:
    """Instead of README command `command` when conftest ran exactly it once for this test run (`shared`: the
    name of the session fixture, :data:`SHARED`): copy what it wrote into the working copy and return a
    command that prints what it printed. Another command (the README changed) returns None: it runs as written.
    """
    fixture, wanted = SHARED[shared]
    if command != wanted or f"DRC_TEST_SHARED_{shared}" not in env:
        return None
    folder = Path(env[f"DRC_TEST_SHARED_{shared}"])
    for path in written_paths(command):
        shutil.copytree(folder / path, cwd / path, dirs_exist_ok=True)
    return f"cat {shlex.quote(str(folder / f'{shared}.stdout'))}"


def _paper_from_the_shared_run(args: str, cwd: Path, env: dict) -> str:
    """Instead of ``drc-cosim paper ARGS``: a copy of the same command's run of this test run (conftest
    ``paper_job``), or the command itself if the README's arguments differ from that run's."""
    return _shared_run("drc-cosim paper" + args, "paper", env, cwd) or "drc-cosim paper" + args


def _compare_from_the_shared_run(args: str, cwd: Path, env: dict) -> str:
    """Instead of ``drc-cosim compare ARGS``: a copy of the same command's run of this test run (conftest
    ``tiny_study``), or, for other arguments, the command on the tiny study (``--study tiny`` appended; the
    default study takes up to 10 min on 2 cores) resuming a copy of that run's ``runs.jsonl``."""
    command = "drc-cosim compare" + args
    done = _shared_run(command, "compare", env, cwd)
    if done:
        return done
    out = cwd / (written_paths(command) or ["out/study"])[0]
    out.mkdir(parents=True, exist_ok=True)
    shutil.copy2(Path(env["DRC_TEST_SHARED_compare"]) / "out" / "study" / "runs.jsonl", out / "runs.jsonl")
    return f"{command} --study tiny"


SHARED = {"paper": ("paper_job", README_PAPER), "compare": ("tiny_study", README_COMPARE)}
"""README commands that conftest runs once per test run (name: (session fixture, the command)): their step
copies what that run wrote (`_shared_run`). Each is deterministic and a few dozen seconds of CPU; other tests
check the same run's files (tests/test_paper_cosim.py, tests/test_study.py)."""


SUBSTITUTIONS = [
    # (regex on one command of an && chain, replacement: a shell command template, or a function of (args,
    #  working copy) returning the command to run instead or, for a check, a list of problems; reason)
    (r"^python3? -m pip install (?P<args>.+)$", _check_install,
     "installing would change the environment under test; CI ran it; checked: what it installs is installed"),
    (r"^python3? -m pytest(?!\s+examples/)(?P<args>.*)$",
     r"python3 -m pytest --collect-only -q -p no:cacheprovider --assert=plain\g<args>",
     "the suite cannot run itself from inside itself; CI runs it; checked: it collects (a user's folder such as "
     "examples/ci runs as written). Collecting runs no assert, so they are not rewritten (--assert=plain: half "
     "the collection's CPU time); the suite's own run rewrites them"),
    (r"^drc-cosim tune\b(?P<args>.*)$", r"drc-cosim tune\g<args> --quick",
     "the full search takes minutes on 2 shared cores; --quick runs the same code from one grid point"),
    (r"^drc-cosim paper\b(?P<args>.*)$", _paper_from_the_shared_run,
     "the paper job is deterministic and runs once per test run, exactly this command from a folder holding the "
     "session's FMUs in ./fmus (tests/conftest.py paper_job, whose files test_paper_cosim checks): the step copies "
     "what it wrote and printed, and the markers check its numbers"),
    (r"^drc-cosim compare\b(?P<args>.*)$", _compare_from_the_shared_run,
     "the tiny study is deterministic and runs once per test run, exactly this command from an empty folder "
     "(tests/conftest.py tiny_study: 17 runs on a LocalCluster, analysis, tables, figures; test_study checks its "
     "numbers and resumes it): the step copies what it wrote and printed. The default study takes up to 10 min "
     "on 2 cores: a README command on it runs on the tiny study, resuming a copy of its runs"),
]


# -- the README as steps --------------------------------------------------------------------------

@dataclass
class Block:
    line: int                      # 1-based line of the opening fence
    info: str                      # the info string: language, then attributes
    text: str
    outputs: list = field(default_factory=list)   # expected-output blocks after a bash block

    @property
    def lang(self) -> str:
        return self.info.split()[0] if self.info.split() else ""

    def attr(self, name: str) -> str | None:
        for word in self.info.split()[1:]:
            key, _, value = word.partition("=")
            if key == name:
                return value or ""
        return None


FENCE = re.compile(r"^(`{3,})(.*)$")


def parse_readme(text: str) -> list:
    """The README's fenced blocks in order; output blocks attached to their bash block."""
    lines = text.splitlines()
    steps, i, last_bash = [], 0, None
    while i < len(lines):
        m = FENCE.match(lines[i])
        if m:
            fence, info, start = m.group(1), m.group(2).strip(), i
            i += 1
            body = []
            while i < len(lines) and not lines[i].startswith(fence):
                body.append(lines[i])
                i += 1
            block = Block(start + 1, info, "\n".join(body) + "\n")
            if block.lang == "bash":
                steps.append(block)
                last_bash = block
            elif last_bash is not None and (block.attr("file") is not None or block.attr("stdout") is not None):
                last_bash.outputs.append(block)
            else:
                steps.append(block)
                last_bash = None
        i += 1
    return steps


def commands(bash: str) -> list[tuple[str, list[str]]]:
    """(command, paths from '# writes:' comments) for each logical line of a bash block."""
    out, pending = [], ""
    for raw in bash.splitlines():
        line = raw.rstrip()
        if pending:
            line = pending + " " + line.lstrip()
            pending = ""
        if line.endswith("\\"):
            pending = line[:-1].rstrip()
            continue
        stripped = line.strip()
        if not stripped:
            continue
        writes = re.search(r"#\s*writes:\s*(.+)$", stripped)
        paths = [p.strip() for p in re.split(r"[,\s]+", writes.group(1)) if p.strip()] if writes else []
        if stripped.startswith("#"):
            if out and paths:
                out[-1][1].extend(paths)
            continue
        out.append((stripped, paths))
    return out


def split_chain(command: str) -> list[str]:
    """The parts of an ``a && b`` chain (``&&`` inside quotes does not split)."""
    parts, current, quote = [], [], None
    i = 0
    while i < len(command):
        ch = command[i]
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif command.startswith("&&", i):
            parts.append("".join(current).strip())
            current = []
            i += 2
            continue
        current.append(ch)
        i += 1
    parts.append("".join(current).strip())
    return [p for p in parts if p]


def strip_comment(command: str) -> str:
    """`command` without a trailing ``# comment`` (a ``#`` inside quotes or a word stays)."""
    quote = None
    for i, ch in enumerate(command):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or command[i - 1].isspace()):
            return command[:i].rstrip()
    return command


def written_paths(command: str) -> list[str]:
    """Values of the output options of `command` (not for pip or pytest, whose -o means otherwise)."""
    try:
        words = shlex.split(command, comments=True)
    except ValueError:
        return []
    if any(w in ("pip", "pytest") for w in words[:4]):
        return []
    return [words[k + 1] for k, w in enumerate(words[:-1]) if w in ("-o", "--out", "--output", "--output-file")]


# -- running --------------------------------------------------------------------------------------

STEPS = parse_readme(README.read_text(encoding="utf-8")) if README.exists() else []


def _copy_tree(dest: Path) -> None:
    try:
        listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=REPO,
                                capture_output=True, check=True).stdout.decode().split("\0")
    except (OSError, subprocess.CalledProcessError):
        shutil.copytree(REPO, dest, dirs_exist_ok=True, ignore=shutil.ignore_patterns(
            ".git", "__pycache__", "*.fmu", "out", "results", ".pytest_cache"))
        return
    for name in filter(None, listed):
        src = REPO / name
        if src.is_file() and not fnmatch.fnmatch(name, "*.fmu"):
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)


@pytest.fixture(scope="module")
def work(tmp_path_factory, fmu_dir):
    """A copy of the working tree with the FMUs built in it, and the environment commands run in.

    The session's FMUs (the same build of the same sources) are copied into ``fmus/`` first, so
    ``drc-cosim build`` there finds them up to date (its content-hash check) instead of compiling
    both again; a source that differs from the session's rebuilds as before.
    """
    root = tmp_path_factory.mktemp("readme")
    _copy_tree(root)
    (root / "fmus").mkdir(exist_ok=True)
    for fmu in fmu_dir.glob("*.fmu"):
        shutil.copy2(fmu, root / "fmus" / fmu.name)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep),
               MPLBACKEND="Agg", DRC_COSIM_PRESETS=str(root / ".presets"))  # tune writes there, not into ~
    proc = subprocess.run("drc-cosim build", shell=True, cwd=root, env=env, capture_output=True, text=True,
                          timeout=TIMEOUT)
    assert proc.returncode == 0, f"drc-cosim build in the working copy failed:\n{proc.stdout}\n{proc.stderr}"
    return root, env


def _run(part: str, root: Path, env: dict) -> tuple[str, str]:
    """Run one command (after substitution); return (stdout, what was run); fail with the output."""
    part = strip_comment(part)
    for pattern, replacement, reason in SUBSTITUTIONS:
        m = re.match(pattern, part)
        if m:
            if callable(replacement):
                done = replacement(m.group("args"), root, env)
                if isinstance(done, str):   # the command to run instead
                    part = done
                    break
                assert not done, f"{part!r} ({reason}):\n  " + "\n  ".join(done)
                return "", f"checked: {part}"
            part = m.expand(replacement)
            break
    proc = subprocess.run(["bash", "-c", part], cwd=root, env=env, capture_output=True, text=True, timeout=TIMEOUT)
    assert proc.returncode == 0, (f"README command exited {proc.returncode}: {part}\n--- stdout\n{proc.stdout[-4000:]}"
                                  f"\n--- stderr\n{proc.stderr[-4000:]}")
    return proc.stdout, part


def _assert_written(path: str, root: Path, command: str) -> None:
    hits = [Path(p) for p in glob.glob(str(root / path))]
    assert hits, f"{command!r} should write {path}, which does not exist"
    for p in hits:
        assert (p.is_dir() and any(p.iterdir())) or (p.is_file() and p.stat().st_size > 0), f"{path} is empty"


def _check_file_excerpt(block: Block, root: Path) -> None:
    path = root / block.attr("file")
    assert path.is_file(), f"README line {block.line}: the excerpt's file {block.attr('file')} was not written"
    shown = list(csv.reader(ln for ln in block.text.splitlines() if ln.strip()))
    header, *rows = list(csv.reader(path.read_text(encoding="utf-8").splitlines()))
    assert shown[0] == header, f"README line {block.line}: header {shown[0]}, {block.attr('file')} has {header}"
    first = {}
    for row in rows:
        first.setdefault(row[0], row)  # a time written twice (an event) is shown by its first row
    for row in shown[1:]:
        candidates = [r for k, r in first.items() if matches(row[0], k)]
        assert candidates, f"README line {block.line}: no row with first value {row[0]} in {block.attr('file')}"
        assert any(len(r) == len(row) and all(matches(s, a) for s, a in zip(row, r)) for r in candidates), (
            f"README line {block.line}: shown {','.join(row)}, {block.attr('file')} has {','.join(candidates[0])}")


def _check_stdout(block: Block, stdout: str) -> None:
    produced = stdout.splitlines()
    for row in (ln for ln in block.text.splitlines() if ln.strip()):
        assert any(matches(row, ln) for ln in produced), (
            f"README line {block.line}: {row!r} not in the output:\n{stdout[-3000:]}")


def _step_id(step) -> str:
    if not isinstance(step, Block):
        return f"{step.doc}:{step.line}-{type(step).__name__}-{step.path}"
    first = step.text.strip().splitlines()[0][:40] if step.text.strip() else ""
    return f"L{step.line}-{step.lang}-{first}"


DOCS = [README, *sorted((REPO / "docs").glob("*.md"))]
"""Every Markdown document whose markers are checked: the README and docs/*.md."""


def doc_markers() -> list:
    """The markers of every document that read a file a README command writes (after the commands, in order)."""
    found = []
    for doc in DOCS:
        if doc.exists():
            name = doc.relative_to(REPO).as_posix() if doc.is_relative_to(REPO) else doc.name
            found += [m for m in docs_markers.markers(doc.read_text(encoding="utf-8"), name)
                      if not docs_markers.committed(m)]
    return found


CHECKED = [s for s in STEPS if s.lang in ("bash", "python") or (s.lang == "toml" and s.text.lstrip().startswith("#"))]
CHECKED += doc_markers()


def test_readme_has_commands_to_check():
    assert any(isinstance(s, Block) and s.lang == "bash" and commands(s.text) for s in STEPS), \
        "README.md has no ```bash block with a command"


@pytest.mark.fmu  # builds FMUs and runs the commands as subprocesses
@pytest.mark.slow
@pytest.mark.parametrize("step", CHECKED, ids=[_step_id(s) for s in CHECKED])
def test_readme_step(step, work, request):
    root, env = work
    for name, (fixture, command) in SHARED.items():
        if isinstance(step, Block) and step.lang == "bash" and re.search(rf"\b{re.escape(' '.join(command.split()[:2]))}\b", step.text):
            folder = request.getfixturevalue(fixture)
            env = dict(env, **{f"DRC_TEST_SHARED_{name}": str(folder.parents[1] if name == "compare" else folder)})
    if not isinstance(step, Block):
        problems = docs_markers.check(step, root)
        assert not problems, "\n".join(problems)
    elif step.lang == "toml":
        path = step.text.lstrip().splitlines()[0].lstrip("#").strip()
        assert (root / path).is_file(), f"README line {step.line}: the TOML block names {path}, which does not exist"
        assert tomllib.loads(step.text) == tomllib.loads((root / path).read_text(encoding="utf-8")), (
            f"README line {step.line}: the TOML block differs from {path}")
    elif step.lang == "python":
        if step.attr("norun") is not None:
            pytest.skip("python norun: the README marks this block as not runnable")
        proc = subprocess.run([sys.executable, "-"], input=step.text, cwd=root, env=env, capture_output=True,
                              text=True, timeout=TIMEOUT)
        assert proc.returncode == 0, f"README line {step.line}: the Python block failed:\n{proc.stderr[-4000:]}"
    else:
        stdout = []
        for command, writes in commands(step.text):
            for part in split_chain(command):
                out, ran = _run(part, root, env)
                stdout.append(out)
                for path in written_paths(ran):
                    _assert_written(path, root, part)
            for path in writes:
                _assert_written(path, root, command)
        for block in step.outputs:
            if block.attr("file") is not None:
                _check_file_excerpt(block, root)
            else:
                _check_stdout(block, "".join(stdout))


def repo_paths(text: str, top: set[str]) -> list[str]:
    """Paths the README names: Markdown link targets and backticked words under a top-level entry of the repo.

    Built or written files are not in the repository and are left out: ``*.fmu`` and anything with
    a placeholder (``<name>``, ``*``); a word whose first part is not in `top` is no path of ours.
    """
    words = re.findall(r"\]\(([^)#\s]+)", text) + [w.split()[0] for w in re.findall(r"`([^`\n]+)`", text) if w.split()]
    return sorted({w.rstrip(".,;:") for w in words if not re.match(r"^[a-z]+:", w) and "/" in w
                   and w.split("/")[0] in top and not re.search(r"[<>*]", w) and not w.endswith(".fmu")})


def test_every_fenced_block_says_what_it_is():
    """An untagged block is most likely output that nobody checks: tag it ``csv file=PATH``, ``text stdout``,
    or with its language (``text`` for prose that is neither)."""
    untagged = [s.line for s in STEPS if isinstance(s, Block) and not s.info]
    untagged += [b.line for s in STEPS if isinstance(s, Block) for b in s.outputs if not b.info]
    assert not untagged, (f"{README.name}: fenced blocks without an info string at lines {untagged}; an expected "
                          "output is tagged 'csv file=PATH' or 'text stdout' (see this test's docstring)")


def test_every_repository_path_the_readme_names_exists():
    top = {p.name for p in REPO.iterdir() if p.name not in (".git", "results", "out")}
    text = README.read_text(encoding="utf-8")
    missing = [p for p in repo_paths(text, top) if not (REPO / p).exists()]
    assert not missing, f"{README.name} names paths that do not exist: {', '.join(missing)}"


# -- the checker itself, on made-up README text (no commands run) ---------------------------------

def test_parser_reads_commands_and_outputs():
    text = ("intro\n```bash\nfmpy simulate a.fmu \\\n    --output-file x.csv  # writes: y.csv\n# a comment\n"
            "drc-cosim paper -o out && echo done\n```\nSome prose.\n```csv file=x.csv\ntime,q\n0.5,0\n```\n")
    (bash,) = parse_readme(text)
    assert [c for c, _ in commands(bash.text)] == ["fmpy simulate a.fmu --output-file x.csv  # writes: y.csv",
                                                   "drc-cosim paper -o out && echo done"]
    assert commands(bash.text)[0][1] == ["y.csv"]
    assert split_chain("a 'x && y' && b") == ["a 'x && y'", "b"]
    assert strip_comment("drc-cosim ssp export a b.ssp   # SystemStructure.ssd + 'x'") == "drc-cosim ssp export a b.ssp"
    assert strip_comment("echo '# not a comment' x#y") == "echo '# not a comment' x#y"
    assert written_paths("fmpy simulate a.fmu --output-file x.csv  # writes: y.csv") == ["x.csv"]
    assert written_paths("python3 -m pytest -o addopts=") == []
    assert [b.attr("file") for b in bash.outputs] == ["x.csv"]


def test_excerpt_and_stdout_checks_catch_a_drifted_number(tmp_path):
    (tmp_path / "x.csv").write_text('"time","q"\n0.5,0.0\n0.7,0.0078598612\n', encoding="utf-8")
    _check_file_excerpt(Block(1, "csv file=x.csv", "time,q\n0.7,0.00785986\n"), tmp_path)
    with pytest.raises(AssertionError, match="shown 0.7,0.0078598"):
        _check_file_excerpt(Block(1, "csv file=x.csv", "time,q\n0.7,0.0078598\n"), tmp_path)
    with pytest.raises(AssertionError, match="no row"):
        _check_file_excerpt(Block(1, "csv file=x.csv", "time,q\n0.9,0.7\n"), tmp_path)
    _check_stdout(Block(1, "text stdout", "drc_b: 4000 steps\n"), "x\ndrc_b: 4000 steps\n")
    with pytest.raises(AssertionError):
        _check_stdout(Block(1, "text stdout", "drc_b: 4000 steps\n"), "drc_b: 3999 steps\n")


def test_repo_paths_takes_links_and_backticked_paths_under_the_repo():
    text = ("See [the law](docs/drc.md) and `benchmarks/bench_x.py --real`, `fmus/A.fmu`, `<out>/<name>.csv`,\n"
            "`get_state()/set_state()`, `results/paper/` and [web](https://x.org/a/b).")
    assert repo_paths(text, {"docs", "benchmarks", "fmus"}) == ["benchmarks/bench_x.py", "docs/drc.md"]
