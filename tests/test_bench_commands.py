"""``auv-cosim benchmark --commands`` times each command in a fresh process,
in this checkout and, with ``--against``, in another one, round by round."""
import json
from pathlib import Path


from cosim.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_the_commands_are_timed_in_both_checkouts_round_by_round(tmp_path, monkeypatch, capsys):
    import cosim.bench.commands as bench

    monkeypatch.setattr(bench, "COMMANDS", {"--help": ["--help"], "list": ["list"]})
    out = tmp_path / "commands.json"
    assert main(["benchmark", "--commands", "--repeat", "2", "--against", str(ROOT),
                 "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    printed = capsys.readouterr().out
    assert f"against {ROOT}:" in printed and "this checkout:" in printed
    for figures in (res["commands"], res["against"]["commands"]):
        assert set(figures) == {"--help", "list"}
        for r in figures.values():
            assert len(r["all_s"]) == 2  # the warm-up round is not counted
            assert 0 < r["best_s"] <= r["median_s"] < 30
            assert r["cpu_median_s"] > 0 and r["computation_median_s"] is None
    assert res["against"]["checkout"] == str(ROOT)


def test_against_what_is_not_a_checkout_is_refused_before_the_work(tmp_path, capsys):
    assert main(["benchmark", "--commands", "--against", str(tmp_path)]) == 2
    assert "not a checkout of this project" in capsys.readouterr().err
    assert main(["benchmark", "--against", str(ROOT)]) == 2
    assert "only with --commands" in capsys.readouterr().err


def test_the_commands_are_timed_as_python_runs_by_default_with_bytecode(monkeypatch, capsys,
                                                                        tmp_path):
    """Told not to write bytecode, every process compiles the sources again:
    the benchmark times the commands without that switch, and says so."""
    import subprocess

    import cosim.bench.commands as bench

    seen = []
    real = subprocess.run

    def run(argv, **kw):
        seen.append(kw["env"].get("PYTHONDONTWRITEBYTECODE"))
        return real(argv, **kw)

    monkeypatch.setenv("PYTHONDONTWRITEBYTECODE", "1")
    monkeypatch.setattr(bench.subprocess, "run", run)
    monkeypatch.setattr(bench, "COMMANDS", {"--help": ["--help"]})
    out = tmp_path / "commands.json"
    assert main(["benchmark", "--commands", "--repeat", "1", "--json", str(out)]) == 0
    assert seen == [None, None]  # the warm-up round and the timed one
    assert "PYTHONDONTWRITEBYTECODE is set here" in capsys.readouterr().out
    assert "unset" in json.loads(out.read_text())["machine"]["bytecode"]
