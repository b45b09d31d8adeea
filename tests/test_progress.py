"""drc_cosim.progress: one redrawn line on a terminal, a few plain lines elsewhere, queues from workers."""

from __future__ import annotations

import io
import multiprocessing as mp
import os
import queue
import re

import pytest

from drc_cosim.progress import Progress, Reporter, reporter


def _run(progress: Progress, name: str, n: int = 4000, every: int = 100, stop: int | None = None) -> None:
    """Report like drc_cosim.master.Master.run: every `every` steps and once at the end."""
    last = n if stop is None else stop
    for k in range(every, last + 1, every):
        progress.update(name, k, n)
    if last % every:
        progress.update(name, last, n)


def test_plain_stream_gets_a_start_line_quarter_lines_and_no_carriage_return():
    out = io.StringIO()
    p = Progress(["drc_b"], stream=out)
    assert not p.tty
    _run(p, "drc_b")
    p.update("drc_b", 4000, 4000)  # the master reports the last step again at the end: no second end line
    p.close()
    text = out.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    # first report (2 %), then 25, 50, 75, 100 %: five lines, the last one the end state
    assert len(lines) == 5, lines
    assert [re.search(r"\((\d+) %\)", s).group(1) for s in lines] == ["2", "25", "50", "75", "100"]
    assert lines[-1].endswith("drc_b: step 4000/4000 (100 %)")
    assert all(re.match(r"\[\s*\d+\.\d s\] ", s) for s in lines)


def test_plain_lines_follow_the_mean_over_runs_and_show_queued_and_failed_runs():
    out = io.StringIO()
    p = Progress(["inner", "drc_a"], stream=out)
    _run(p, "inner")                   # alone it brings the mean to 50 %
    _run(p, "drc_a", stop=1200)        # 50 + 15 %: no new milestone
    p.fail("drc_a")
    p.close()
    lines = out.getvalue().splitlines()
    assert len(lines) == 4, lines      # 1 %, 25 %, 50 % (inner done), final
    assert lines[0].endswith("inner 2 %  drc_a queued")
    assert lines[2].endswith("inner 100 %  drc_a queued")
    assert lines[-1].endswith("inner 100 %  drc_a failed")


def test_plain_every_none_writes_nothing():
    out = io.StringIO()
    with Progress(["a", "b"], stream=out, plain_every=None) as p:
        _run(p, "a")
        _run(p, "b")
    assert out.getvalue() == ""


def test_bad_plain_every_is_refused_with_its_value():
    with pytest.raises(ValueError, match="plain_every = 0"):
        Progress(["a"], stream=io.StringIO(), plain_every=0)


def _read_all(fd: int) -> str:
    chunks = []
    os.set_blocking(fd, False)
    while True:
        try:
            data = os.read(fd, 65536)
        except (BlockingIOError, OSError):
            break
        if not data:
            break
        chunks.append(data)
    return b"".join(chunks).decode()


def test_terminal_gets_a_rich_display_redrawn_in_place_and_left_on_screen():
    master, slave = os.openpty()
    try:
        with os.fdopen(slave, "w", closefd=False) as tty:
            p = Progress(["drc_b", "drc_c"], stream=tty, min_interval=0.01)
            assert p.tty
            _run(p, "drc_b", n=400, every=100)
            p.fail("drc_c")
            p.close()
        text = _read_all(master)
    finally:
        os.close(master)
        os.close(slave)
    assert "\x1b[" in text                            # redrawn in place with cursor controls
    final = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", text).replace("\r", "\n").splitlines()
    assert any("drc_b" in ln and "100%" in ln for ln in final), final
    assert any("drc_c" in ln and "failed" in ln for ln in final), final


def test_terminal_form_is_silent_when_quiet():
    out = io.StringIO()
    with Progress(["a"], stream=out, tty=True, plain_every=None) as p:
        _run(p, "a")
    assert out.getvalue() == ""


def test_reporter_puts_one_tuple_per_whole_percent():
    q = queue.Queue()
    report = reporter(q, "drc_c")
    for k in range(0, 4001):
        report(k, 4000)
    items = []
    while not q.empty():
        items.append(q.get())
    assert len(items) == 101
    assert items[-1] == ("drc_c", 4000, 4000)


def test_listen_drains_a_queue_until_close():
    q = queue.Queue()
    out = io.StringIO()
    p = Progress(["x", "y"], stream=out)
    p.listen(q)
    for name in ("x", "y"):
        report = reporter(q, name)
        for k in range(100, 2001, 100):
            report(k, 2000)
    p.close()
    assert out.getvalue().splitlines()[-1].endswith("x 100 %  y 100 %")
    assert p.fraction() == 1.0


def _worker(q, name):
    report = reporter(q, name)
    for k in range(100, 1001, 100):
        report(k, 1000)


@pytest.mark.fmu  # spawns worker processes
def test_progress_from_spawned_worker_processes_through_a_multiprocessing_queue():
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    out = io.StringIO()
    p = Progress(["w1", "w2"], stream=out)
    p.listen(q)
    workers = [ctx.Process(target=_worker, args=(q, n)) for n in ("w1", "w2")]
    for w in workers:
        w.start()
    for w in workers:
        w.join(timeout=60)
        assert w.exitcode == 0
    p.close()
    assert out.getvalue().splitlines()[-1].endswith("w1 100 %  w2 100 %")


def test_reporter_keeps_warnings_when_quiet_and_gives_a_silent_progress():
    out = io.StringIO()
    r = Reporter(quiet=True, stream=out)
    r.info("built x")
    r.warning("stale y")
    with r.progress(["a"]) as p:
        _run(p, "a")
    assert out.getvalue() == "warning: stale y\n"
    loud = io.StringIO()
    Reporter(stream=loud).info("built x")
    assert loud.getvalue() == "built x\n"
