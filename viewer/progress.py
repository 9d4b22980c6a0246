"""Progress bars for every long operation: live on a terminal, one line every few seconds in logs."""

from __future__ import annotations

import sys


def progress_bar(total: int, desc: str, enabled: bool = True, unit: str = "step"):
    from tqdm import tqdm

    interval = 0.1 if sys.stderr.isatty() else 5.0
    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled, leave=False, dynamic_ncols=True,
                mininterval=interval)


class StagedProgress:
    """One progress line for a job of named stages: the stage at work, the share of the whole job
    done and an estimate of the time left (tqdm's, from the rate so far).

    ``stages`` maps each stage's name to its expected cost (any unit: seconds estimated from the
    job's size are best, since the estimate of the time left assumes the line moves at a steady
    rate). ``stage(name, total)`` opens a stage whose own work is ``total`` steps; its ``update(n)``
    moves the line by n / total of the stage's cost, and closing the stage moves it to the stage's
    end, so a stage that reports nothing still moves the line when it is done."""

    def __init__(self, stages: dict, enabled: bool = True, desc: str = "bake"):
        from tqdm import tqdm

        self.costs = {name: max(float(cost), 0.0) for name, cost in stages.items()}
        self.total = sum(self.costs.values()) or 1.0
        self.desc = desc
        interval = 0.1 if sys.stderr.isatty() else 5.0
        self._bar = tqdm(total=self.total, desc=desc, disable=not enabled, leave=False, dynamic_ncols=True,
                         mininterval=interval, bar_format="{desc}: {percentage:3.0f}%|{bar}| "
                                                          "[{elapsed}<{remaining}]")
        self.done = 0.0  # cost units of the stages closed, plus the open stage's share so far
        self.names = []  # the stages opened, in order

    def stage(self, name: str, total: float = 1):
        if name not in self.costs:
            raise KeyError(f"stage {name!r} is not one of {', '.join(self.costs)}")
        return _Stage(self, name, total)

    def revise(self, costs: dict) -> None:
        """New expected costs for stages not opened yet (once the job's size is better known)."""
        for name, cost in costs.items():
            if name in self.names:
                raise ValueError(f"stage {name!r} has started: its cost cannot be revised")
            self.costs[name] = max(float(cost), 0.0)
        self.total = sum(self.costs.values()) or 1.0
        self._bar.total = self.total
        self._bar.refresh()

    def _advance(self, amount: float) -> None:
        self.done += amount
        # never past the end in the bar (the stages' shares add up to the total up to rounding)
        self._bar.update(max(0.0, min(amount, self._bar.total - self._bar.n)))

    def close(self) -> None:
        self._bar.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class _Stage:
    def __init__(self, job: StagedProgress, name: str, total: float):
        self.job, self.name = job, name
        self.total = max(float(total), 1e-12)
        self.cost = job.costs[name]
        self.moved = 0.0
        job.names.append(name)
        job._bar.set_description_str(f"{job.desc}: {name}", refresh=True)

    def update(self, n: float = 1) -> None:
        step = min(self.cost * float(n) / self.total, self.cost - self.moved)
        if step > 0:
            self.moved += step
            self.job._advance(step)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if exc[0] is None and self.moved < self.cost:
            self.job._advance(self.cost - self.moved)
            self.moved = self.cost
        return False
