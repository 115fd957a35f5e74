"""The one profile the benchmark scripts print: each operator's share of the CPU time of one call."""

from collections.abc import Callable

import torch


def self_cpu_shares(fn: Callable[[], object], top: int = 12) -> dict[str, float]:
    """Run `fn` once under the torch profiler; the `top` operators by self CPU time, as shares."""
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        fn()
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    ranked = sorted(events, key=lambda e: -e.self_cpu_time_total)[:top]
    return {e.key: round(e.self_cpu_time_total / total, 3) for e in ranked}
