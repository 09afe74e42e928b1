"""Progress in a log is a few plain lines; on a terminal it stays a live bar."""

import io

from tqdm import tqdm

from orchestrator.train_runs import _display, _LogDisplay
from workloads.progress import LogLines, progress_bar, tracked


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_bar_in_a_log_writes_at_most_a_line_every_interval_and_one_when_it_closes():
    clock, log = FakeClock(), io.StringIO()
    bar = LogLines(600, "demonstrations", "seeds", stream=log, interval_s=30, clock=clock)
    for _ in range(600):  # a seed every 0.2 s: 120 s of work
        clock.now += 0.2
        bar.update(1)
        bar.set_postfix(accepted=7, refresh=False)
    bar.close()
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue()
    assert len(lines) == 5  # at 0.2 s, 30.2 s, 60.2 s and 90.2 s, and the closing line
    assert lines[0] == "demonstrations: 1/600 seeds (0%), 0 s"
    assert lines[-1] == "demonstrations: 600/600 seeds (100%), 120 s, accepted=7"


def test_a_disabled_or_empty_bar_in_a_log_writes_nothing():
    log = io.StringIO()
    LogLines(10, "benchmark", "episodes", stream=log, disable=True).update(3)
    LogLines(0, "benchmark", "episodes", stream=log).close()
    assert log.getvalue() == ""


def test_progress_is_a_tqdm_bar_on_a_terminal_and_plain_lines_elsewhere():
    assert isinstance(progress_bar(5, "x", "seeds", stream=Terminal()), tqdm)
    assert isinstance(progress_bar(5, "x", "seeds", stream=io.StringIO()), LogLines)


def test_tracked_yields_every_item_and_counts_it():
    log = io.StringIO()
    assert list(tracked([3, 1, 2], "teachers T=10", "seeds", stream=log)) == [3, 1, 2]
    assert log.getvalue().splitlines()[-1].startswith("teachers T=10: 3/3 seeds (100%)")


def test_training_in_a_log_writes_a_line_per_finished_run_and_the_runs_in_flight_at_most_every_interval():
    clock, log = FakeClock(), io.StringIO()
    budgets = {"bc/run-0": 100, "dqn/run-0": 20_000}
    display = _LogDisplay(budgets, {"bc/run-0": "epoch", "dqn/run-0": "env step"}, True, log, 30, clock)
    for second in range(1, 91):  # the loop asks for a snapshot every second
        clock.now = second
        steps = min(20_000, second * 250)
        snapshot = {"dqn/run-0": {"timesteps": steps, "eval_return": 12.5 if steps >= 5000 else None}}
        snapshot["bc/run-0"] = {"timesteps": 100, "done": True} if second >= 10 else {"timesteps": second * 10}
        if steps == 20_000:
            snapshot["dqn/run-0"]["done"] = True
        display.update(snapshot)
    lines = log.getvalue().splitlines()
    assert lines == [
        "training: bc/run-0 done (1/2 runs, 10 s)",
        "training: 1/2 runs done; dqn/run-0 7500/20000 env steps (eval return 12.50)",
        "training: 1/2 runs done; dqn/run-0 15000/20000 env steps (eval return 12.50)",
        "training: dqn/run-0 done (2/2 runs, 80 s)",
    ]


def test_the_training_display_follows_whether_stderr_is_a_terminal(monkeypatch):
    monkeypatch.setattr("sys.stderr", io.StringIO())
    assert isinstance(_display({"bc/run-0": 1}, {"bc/run-0": "epoch"}, True), _LogDisplay)
    monkeypatch.setattr("sys.stderr", Terminal())
    assert not isinstance(_display({"bc/run-0": 1}, {"bc/run-0": "epoch"}, True), _LogDisplay)
