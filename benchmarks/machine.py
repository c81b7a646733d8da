"""What the hypervisor took from this machine while a figure was measured.

This 2-core machine is a virtual one, and its speed swings by 2× within an hour: most of it is
CPU *steal*, time the hypervisor gave to others while ours was ready to run (``top``'s ``st``;
50 % at times on 2026-12-14). A figure is then slow by about that share, while ratios measured
in the same run and the same minute hold. The benchmarks print the steal next to their times.
"""

from __future__ import annotations

from pathlib import Path


def _cpu_times() -> tuple[int, int] | None:
    """The machine's steal and total CPU time so far [clock ticks] (/proc/stat's first line), or
    None where there is no such line (not Linux)."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()
    except (OSError, IndexError):
        return None
    if fields[0] != "cpu" or len(fields) < 9:
        return None
    ticks = [int(v) for v in fields[1:9]]  # user nice system idle iowait irq softirq steal (guest time is within user)
    return ticks[7], sum(ticks)


class Steal:
    """``with Steal() as steal: ...`` — the share of the machine's CPU time that the hypervisor
    stole during the block (``share``, 0..1, None where not measurable); ``note`` is it as a
    suffix for a printed figure."""

    def __enter__(self) -> Steal:
        self.start, self.end = _cpu_times(), None
        return self

    def __exit__(self, *exc) -> None:
        self.end = _cpu_times()

    @property
    def share(self) -> float | None:
        if self.start is None or self.end is None or self.end[1] <= self.start[1]:
            return None
        return (self.end[0] - self.start[0]) / (self.end[1] - self.start[1])

    @property
    def note(self) -> str:
        return "" if self.share is None else f" [CPU steal {100 * self.share:.0f} %]"
