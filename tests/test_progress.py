"""The progress helper: a redrawn bar on a terminal, a line per tenth otherwise, plain callbacks too."""

from __future__ import annotations

import io

from ksyn_runtime.progress import Reporter, report_count, reporter


class Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_plain_stream_gets_a_line_per_tenth_and_the_end():
    out = io.StringIO()
    progress = reporter(out, prefix="")
    for i in range(1, 241):
        report_count(progress, i, 240, "rendered")
    lines = out.getvalue().splitlines()
    assert lines[0] == "rendered 24/240 (10 %)" and lines[-1] == "rendered 240/240 (100 %)"
    assert len(lines) == 10 and "\r" not in out.getvalue()


def test_the_end_reported_again_is_not_printed_again_but_a_new_round_is():
    out = io.StringIO()
    progress = reporter(out, prefix="")
    for i in (1, 2, 2, 2, 2, 2):
        report_count(progress, i, 2, "replayed")
    for i in (1, 2):                                    # the same work again
        report_count(progress, i, 2, "replayed")
    assert out.getvalue().splitlines() == ["replayed 1/2 (50 %)", "replayed 2/2 (100 %)"] * 2
    tty = Tty()
    bar = reporter(tty, prefix="")
    for i in (5, 5, 5):
        report_count(bar, i, 5, "rendered")
    assert tty.getvalue().count("\n") == 1


def test_a_terminal_gets_one_redrawn_bar_ending_in_a_newline(monkeypatch):
    out = Tty()
    progress = reporter(out, prefix="")
    assert isinstance(progress, Reporter) and progress.tty
    for i in range(1, 101):
        report_count(progress, i, 100, "rendered")
    text = out.getvalue()
    assert text.endswith("rendered [" + "#" * 30 + "] 100/100\n")
    assert text.count("\n") == 1 and text.count("\r") >= 2       # drawn in place, at most every 0.1 s
    progress("done")                                            # a message after the bar starts on its own line
    assert out.getvalue().endswith("\ndone\n")


def test_a_message_interrupting_a_bar_starts_a_new_line():
    out = Tty()
    progress = reporter(out, prefix="")
    report_count(progress, 1, 10, "rendered")
    progress("note")
    assert out.getvalue().endswith("] 1/10\nnote\n")


def test_plain_callbacks_and_none_work():
    seen: list[str] = []
    for i in range(1, 21):
        report_count(seen.append, i, 20, "demos")
    assert seen == [f"demos {i}/20" for i in range(2, 21, 2)]
    report_count(None, 1, 2, "x")
    assert reporter(io.StringIO(), quiet=True) is None
