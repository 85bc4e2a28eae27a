"""Long commands show a progress line at a terminal (done, left, an
estimate) and none in a log file or a pipe; a terminal that goes away ends
the line, not the work."""
import io
import re

from cosim.master import Execution
from cosim.master.observers import Progress
from cosim.progress import above, progress_bar
from cosim.studies.campaign import Campaign, perturbed_run

from conftest import scenario


class Terminal(io.StringIO):
    """What a terminal receives."""

    def isatty(self) -> bool:
        return True


class Hangup(Terminal):
    """A terminal closed after ``room`` writes (EIO from then on)."""

    def __init__(self, room: int) -> None:
        super().__init__()
        self.room = room

    def write(self, text: str) -> int:
        self.room -= 1
        if self.room < 0:
            raise OSError(5, "Input/output error")
        return super().write(text)


def _last_line(text: str) -> str:
    return re.split(r"[\r\n]", text.rstrip("\r\n"))[-1]


def test_a_bar_says_what_is_done_what_is_left_and_how_long_it_takes_at_a_terminal():
    term = Terminal()
    with progress_bar(8, "sweep", "run", term, mininterval=0) as bar:
        for _ in range(3):
            bar.update()
    line = _last_line(term.getvalue())
    assert line.startswith("sweep:  38%") and "3/8" in line
    assert re.search(r"\[\d\d:\d\d<\d\d:\d\d", line)  # elapsed < time left


def test_no_bar_in_a_log_file_or_a_pipe():
    log = io.StringIO()
    with progress_bar(8, "sweep", "run", log) as bar:
        bar.update(8)
    assert log.getvalue() == ""


def test_lines_printed_during_a_bar_go_above_it(capsys):
    term = Terminal()
    with progress_bar(2, "campaign", "run", term, mininterval=0) as bar:
        with above(bar):
            print("  seed-000000: ok")
        bar.update()
    assert capsys.readouterr().out == "  seed-000000: ok\n"
    assert term.getvalue().count("campaign:") >= 2  # drawn, lifted, drawn again


def test_a_runs_progress_line_counts_its_macro_steps(fmu_dir):
    term = Terminal()
    sc = scenario(fmu_dir, stop=0.2)
    res = Execution(sc.components, sc.connections, sc.settings, observers=[Progress(term)]).run()
    assert res.failure is None
    line = _last_line(term.getvalue())
    assert line.startswith("co-simulation: 100%") and "1.00k/1.00k" in line


def test_a_terminal_that_goes_away_ends_the_line_not_the_run(fmu_dir):
    term = Hangup(room=2)
    sc = scenario(fmu_dir, stop=0.2)
    res = Execution(sc.components, sc.connections, sc.settings, observers=[Progress(term)]).run()
    assert res.failure is None and len(res.t) == 201


def test_a_campaign_at_a_terminal_counts_its_runs(tmp_path, monkeypatch, capsys):
    term = Terminal()
    monkeypatch.setattr("sys.stderr", term)
    rows = Campaign(tmp_path, [perturbed_run(seed=s, t_end=0.2) for s in range(2)]).run(
        workers=1, progress=lambda r: print(f"  {r['key']}: {r['status']}"))
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert "2/2" in _last_line(term.getvalue())
    assert capsys.readouterr().out.splitlines() == ["  seed-000000: ok", "  seed-000001: ok"]
