"""What ``d3arc run`` shows in the terminal: the live progress (one line per timestep and per event of
mission.jsonl) and the summary at the end."""

from __future__ import annotations

import math
import sys


class Progress:
    """mission.jsonl records -> one compact line per timestep and per event (none with ``out=None``: the
    state is kept all the same)."""

    def __init__(self, robots: int, out=sys.stdout):
        self.out = out
        self.phase = {r: "start" for r in range(robots)}
        self.decision = {r: "-" for r in range(robots)}
        self.scs = {r: 0.0 for r in range(robots)}
        self.cfa = set()
        self.lost = set()
        self.offloads = self.onboard = self.cfa_calls = self.timesteps = 0
        self.ended = False

    def _line(self, t, text: str) -> None:
        if self.out is None:
            return
        when = f"{t:8.1f} s" if isinstance(t, (int, float)) else " " * 10
        print(f"[{when}] {text}", file=self.out, flush=True)

    def _robots(self) -> str:
        parts = []
        for r in sorted(self.phase):
            if r in self.lost:
                parts.append(f"r{r}:lost")
                continue
            tag = "+cfa" if r in self.cfa else ""
            # What the robot did last (its stage-2 decision and SCS) and what it is doing now.
            parts.append(f"r{r}:{self.decision[r]}{tag} {self.scs[r]:.2f}>{self.phase[r]}")
        return "  ".join(parts)

    def feed(self, rec: dict) -> None:
        kind = rec.get("type")
        t = rec.get("t")
        if kind == "mission_start":
            limited = rec.get("limited") or []
            self._line(t, f"mission {rec.get('mission')!r}: {rec.get('robots')} robots, strategy "
                          f"{rec.get('strategy')}, seed {rec.get('seed')}, time limit {rec.get('time_limit_s')} s"
                          f"{', limited-detection ' + str(limited) if limited else ''}")
        elif kind == "command":
            r = rec.get("robot")
            if r in self.phase:
                self.phase[r] = "hover" if rec.get("kind") == "hover" else "move"
        elif kind == "report":
            r = rec.get("robot")
            if r in self.phase:
                self.phase[r] = "ready"
                self.decision[r] = rec.get("decision") or "took-off"
                self.scs[r] = float(rec.get("scs") or 0.0)
                (self.cfa.add if rec.get("in_cfa") else self.cfa.discard)(r)
                if rec.get("task_k", 0) > 0:
                    if rec.get("decision") == "offload":
                        self.offloads += 1
                    elif rec.get("decision"):
                        self.onboard += 1
        elif kind == "timestep":
            self.timesteps += 1
            self._line(rec.get("t_end"), f"k={rec.get('k'):<3} T={rec.get('duration_s', 0.0):5.1f} s "
                                         f"eta={rec.get('eta_k', 0.0):.3f}  {self._robots()}")
        elif kind == "remote_detection":
            capped = " (capped)" if rec.get("capped") else ""
            self._line(t, f"offload: robot {rec.get('robot')} window of task {rec.get('task_k')} "
                          f"({rec.get('frames')} frames) -> RC SCS {rec.get('scs', 0.0):.3f}{capped}")
        elif kind == "cfa":
            self.cfa_calls += 1
            relayed = rec.get("relayed_to") or []
            self._line(t, f"CFA: robot {rec.get('sender')} calls for aid at "
                          f"{xyz(rec.get('position'))} (SCS {rec.get('confidence', 0.0):.3f})"
                          f"{', relayed to ' + str(relayed) if relayed else ''}"
                          f"{'' if rec.get('active', True) else ' (ignored: this strategy has no CFA)'}")
        elif kind == "cfa_exit":
            self.cfa.discard(rec.get("robot"))
            self._line(t, f"CFA: robot {rec.get('robot')} reached the region and leaves the CFA")
        elif kind == "robot_lost":
            self.lost.add(rec.get("robot"))
            self._line(t, f"robot {rec.get('robot')} lost (its presence went away); the mission goes on")
        elif kind == "link_notice":
            self._line(t, f"link: {rec.get('topic')} to {rec.get('dest')} not delivered: {rec.get('reason')}")
        elif kind == "mission_end":
            self.ended = True
            by = rec.get("completed_by")
            self._line(t, f"mission end: {rec.get('reason')}{f' (robot {by})' if by is not None else ''}, "
                          f"success {rec.get('success')}, {rec.get('k')} timesteps")


def xyz(p) -> str:
    """A position as ``(x, y, z)`` in whole metres (as given when it is not a sequence of numbers)."""
    try:
        return "(" + ", ".join(f"{float(c):.0f}" for c in p) + ")"
    except (TypeError, ValueError):
        return str(p)


def print_summary(summary: dict, wall_s: float, out=sys.stdout) -> None:
    def f(v, unit=""):
        if v is None:
            return "-"
        if isinstance(v, float):
            return f"{v:.2f}{unit}"
        return f"{v}{unit}"

    dur = summary.get("mission_duration_s") or 0.0
    ratio = dur / wall_s if wall_s > 0 else math.inf
    print("summary:", file=out)
    print(f"  end {summary.get('end_reason')}, success {summary.get('success')}, false positive "
          f"{f(summary.get('false_positive'))}, time limit reached {summary.get('time_limit_reached')}", file=out)
    print(f"  mission {f(dur, ' s')} (simulated) in {wall_s:.1f} s wall ({ratio:.1f}x real time); "
          f"TUFD {f(summary.get('tufd_s'), ' s')}, MSCS {f(summary.get('mscs'))}", file=out)
    print(f"  movement {f(summary.get('movement_time_s'), ' s')}, computation "
          f"{f(summary.get('computation_time_s'), ' s')}, transmission {f(summary.get('transmission_time_s'), ' s')}; "
          f"{summary.get('timesteps')} timesteps, {summary.get('cfa_calls')} CFA calls", file=out)
    if summary.get("mlfa") is not None:
        print(f"  MLFA {f(summary['mlfa'], ' %')} (look-forward accuracy, mean over robots)", file=out)
    for r, d in sorted((summary.get("robots") or {}).items(), key=lambda kv: int(kv[0])):
        lost = f"lost: {d['lost_because']}" if d.get("lost_because") else "lost"
        flags = [w for w, on in (("limited", d.get("limited_detection")), (lost, d.get("lost"))) if on]
        print(f"  robot {r}{' (' + ', '.join(flags) + ')' if flags else ''}: {d.get('tasks')} tasks, "
              f"{d.get('offloads')} offloaded, {d.get('onboard_full')} full + {d.get('onboard_quantized')} quantized "
              f"on board, max SCS {f(d.get('max_scs'))}, {d.get('cfa_steps')} CFA steps", file=out)
