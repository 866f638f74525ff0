"""Batch bookkeeping: collect per-mesh outcomes, print the closing summary, decide the exit status."""

from __future__ import annotations

from collections import Counter, defaultdict
from typing import Iterable

from owks_cli.stages.common import Outcome

STAGE_ORDER = ("laplacian", "eigen", "describe", "optimize", "retrieve", "evaluate")


class Summary:
    """Outcomes of a batch, grouped by stage."""

    def __init__(self) -> None:
        self._by_key: dict[tuple[str, str], Outcome] = {}

    @property
    def outcomes(self) -> list[Outcome]:
        return list(self._by_key.values())

    def add(self, outcomes: Iterable[Outcome]) -> None:
        """Record outcomes; a later stage re-checking a parent counts once, the most telling status kept."""
        rank = {"reused": 0, "built": 1, "failed": 2}
        for o in outcomes:
            key = (o.mesh_id, o.stage)
            if key not in self._by_key or rank[o.status] > rank[self._by_key[key].status]:
                self._by_key[key] = o

    def failed_ids(self) -> set[str]:
        return {o.mesh_id for o in self.outcomes if o.status == "failed"}

    def lines(self, debug: bool = False) -> list[tuple[str, bool]]:
        """The closing summary as (line, is_failure) pairs: counts per stage, notes, then the failures
        (with their tracebacks when ``debug``)."""
        by_stage: dict[str, Counter] = defaultdict(Counter)
        seconds: dict[str, float] = defaultdict(float)
        for o in self.outcomes:
            by_stage[o.stage][o.status] += 1
            seconds[o.stage] += o.seconds
        out = []
        for stage in sorted(by_stage, key=lambda s: STAGE_ORDER.index(s) if s in STAGE_ORDER else 99):
            c = by_stage[stage]
            out.append((f"{stage:>10}: {c['built']} built, {c['reused']} reused, {c['failed']} failed"
                        f" ({seconds[stage]:.1f} s of work)", False))
        out += [(f"  note {o.mesh_id}: {note}", False) for o in self.outcomes for note in o.notes]
        failed = [o for o in self.outcomes if o.status == "failed"]
        if failed:
            out.append((f"{len(failed)} failed:", True))
            for o in failed:
                out.append((f"  {o.mesh_id}: {o.message}", False))
                if debug and o.detail:
                    out.append((o.detail, False))
        return out
