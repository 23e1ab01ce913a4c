"""Flying one motion command on the mission clock: obstacle check, setpoints, arrival, movement time.

The agent's thread sits in the mission clock while the vehicle flies (so that simulated time can
pass), and looks at the vehicle once per ``tick_s`` of that clock through telemetry stamped at the
current time. The movement time is measured, on the mission clock, from the command to the first
sample that shows the vehicle settled at its goal (position within ``arrive_m``, heading within
``arrive_yaw_deg``, speed under ``settle_speed_m_s``).

The obstacle check runs on the whole displacement before the vehicle moves (with sd_min, as the
paper), and again on what is left of it at every tick with the newest ranges. In flight, sd_min alone
would be too late: at 5 m/s a multirotor braking at 3 m/s^2 (PX4's MPC_ACC_HOR) needs 4 m to stop, and
it sees its LiDARs and acts only once per tick. So the in-flight check widens sd_min by the braking
distance at the present speed and the distance flown in one tick and one LiDAR period, for the
obstacles the rest of the move would bring within sd_min (a goal short of them needs no cut); the
goal is then cut back to where the check allows from the current position, and the vehicle comes to
rest before sd_min instead of in the obstacle (measured: 6.8 m short of a tree approached at 5 m/s).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Callable

from .autopilot import AutopilotLink, AutopilotTimeout, ObstacleRanges, Telemetry, VehicleDown
from .autopilot.telemetry import yaw_error_deg
from .obstacle import VERTICAL_ELEVATION_DEG, ObstacleCheck, check_motion
from .runner import LinkRunner

log = logging.getLogger("uav_agent.motion")

TELEMETRY_WALL_S = 1.0     # wall seconds to wait for the sample due now before the clock is nudged on
TELEMETRY_TRIES = 20
STAMP_SLACK_MS = 3
IMMEDIATE_WALL_S = 0.2  # wall seconds a link call may take before it is taken to wait for the vehicle
REQUEST_WALL_S = 5.0    # wall seconds a started request may take to leave MAVSDK
ANSWER_WALL_S = 0.3     # wall seconds after a step for an answer that step carried to reach the call
INPUT_WALL_S = 1.0      # wall seconds a step's MAVLink may take to get through MAVSDK before it is given up
BRAKE_M_S2 = 3.0        # horizontal braking the in-flight guard counts on (PX4's MPC_ACC_HOR default)
# Vertical braking it counts on for the downward sensor: well under PX4's MPC_ACC_DOWN_MAX (3 m/s^2),
# because a position controller shapes its approach to a goal more gently (flight-sim's at 1.2 m/s^2):
# counted at 3, a descent onto a tree top stopped 0.6 m above it, at 1 it stops 1.3 m above it (the e2e
# test, on a 4x wall clock).
BRAKE_DOWN_M_S2 = 1.0


def next_grid_time(now_s: float, period_s: float) -> float:
    """The first instant of the mission-wide grid of ``period_s`` strictly after ``now_s``.

    Every agent ticks on the same grid (k * period), not on its own phase: the lockstep master then
    grants one step for all the robots that tick, where agents ticking at their own phases would cut
    every tick into one grant per robot and make each wait for the others in turn. Rounded to the
    microsecond so that every process computes the very same float for the same instant.
    """
    k = math.floor(now_s / period_s + 1e-6) + 1
    return round(k * period_s, 6)


class NotedClock:
    """The mission clock as the agent's vehicle needs it in lockstep (flight_sim/mission_host.py's gate).

    Before every time request it releases what the link held back, and notes how many MAVLink
    packets have gone to the vehicle (``mavlink_seq``): the master starts no step before the vehicle
    has applied them. While the request stands (time may pass) the link holds what MAVSDK sends, so
    that nothing reaches the vehicle in the middle of a step. Long waits (sensing, computing, waiting
    for the RC) are cut into slices of ``slice_s`` on the agents' common grid, so that the held PX4
    setpoint stream still reaches the vehicle faster than PX4's offboard rule (more than 2 Hz; the
    loss failsafe trips after COM_OF_LOSS_T = 1 s). No shorter: every slice is a round trip through
    the lockstep for this agent. On the wall clock, or with a link that cannot count its packets, it
    is the clock itself.
    """

    def __init__(self, clock, link: AutopilotLink, slice_s: float = 0.4):
        self._clock, self._link, self.slice_s = clock, link, slice_s

    def __getattr__(self, name):
        return getattr(self._clock, name)

    @property
    def gated(self) -> bool:
        """Whether mission time passes only as this agent asks for it (lockstep with a counting link)."""
        return self._link.transport is not None and hasattr(self._clock, "set_note")

    def _request(self, call, until: float):
        transport = self._link.transport
        # What the agent sent is queued in MAVSDK and leaves from its thread: it must be counted in
        # the note (so the gate waits for it), not slip out in the middle of the step.
        deadline = time.monotonic() + REQUEST_WALL_S
        while not self._link.messages_on_the_wire() and time.monotonic() < deadline:
            time.sleep(0.0005)
        sent = transport.release(keep_holding=True)
        self._clock.set_note("mavlink_seq", sent)
        try:
            return call(until)
        finally:
            transport.release()

    # ``stop`` (sleep, sleep_until, wait_for): looked at between slices; once it is true the wait ends
    # early. The agent passes "the mission has ended", so that it does not fly, sense or wait out a
    # task nobody will read while every other participant's clock waits for it.
    def sleep(self, dt: float, stop: Callable[[], bool] | None = None) -> None:
        self.sleep_until(self._clock.now() + max(0.0, float(dt)), stop)

    def sleep_until(self, t: float, stop: Callable[[], bool] | None = None) -> None:
        if not self.gated and stop is None:
            return self._clock.sleep_until(t)
        while self._clock.now() < t - 1e-9 and not (stop is not None and stop()):
            until = min(t, next_grid_time(self._clock.now(), self.slice_s))
            if self.gated:
                self._request(self._clock.sleep_until, until)
            else:
                self._clock.sleep_until(until)

    def wait_for(self, predicate=None, timeout_s: float | None = None, stop: Callable[[], bool] | None = None):
        if not self.gated and stop is None:
            return self._clock.wait_for(predicate, timeout_s)
        deadline = math.inf if timeout_s is None else self._clock.now() + max(0.0, float(timeout_s))
        while True:
            until = min(next_grid_time(self._clock.now(), self.slice_s), deadline)
            def wait(_until, until=until):
                return self._clock.wait_for(predicate, until_s=until)
            got = self._request(wait, deadline) if self.gated else wait(deadline)
            if got is not None or self._clock.now() >= deadline - 1e-9 or (stop is not None and stop()):
                return got


class Vehicle:
    """The autopilot link as the agent's (blocking) thread sees it, on the mission clock ``clock``.

    ``time_boot_ms`` and the mission clock: in simulation flight-sim keeps both, and they are the
    same clock; on real hardware they differ by the autopilot's boot time, which :meth:`calibrate`
    measures once.

    Which sample is "the one at time t": the autopilot streams LOCAL_POSITION_NED on a fixed grid of
    its clock (a period and a phase, learnt from the stream), so the sample at t is the one stamped at
    the last grid point at or before t. Waiting for exactly that stamp, rather than taking whatever
    arrived last, makes the choice independent of how fast datagrams travel on a loaded machine.
    """

    def __init__(self, runner: LinkRunner, link: AutopilotLink, clock, *, tick_s: float = 0.1,
                 range_period_s: float | None = None):
        self.runner, self.link, self.tick_s = runner, link, tick_s
        self.raw_clock = clock
        self.clock = NotedClock(clock, link)
        self.offset_ms = 0
        self._period_ms = 0
        self._phase_ms = 0
        # The range sensors' grid: their period (the sensors' rate, from the scenario) and a phase taken
        # from the first readings (None until some arrive); 0: unknown, the newest readings are used.
        self._range_period_ms = int(round(range_period_s * 1000.0)) if range_period_s else 0
        self._range_phase_ms: int | None = None

    def call(self, coro, timeout_s: float | None = 300.0):
        """Run a link coroutine to its end, letting mission time pass meanwhile.

        The vehicle answers commands only as its simulation steps, and it steps only while every
        participant sits in the clock: so the agent waits in the clock, one tick at a time.
        """
        # The call starts from everything the vehicle said up to now, not from what happens to have
        # got through MAVSDK yet.
        self.take_in()
        # What needs no reply (a setpoint) is done at once: no mission time may pass for it. A call
        # that waits for the vehicle's next messages (an answer to a request it has sent, a state)
        # gets them only as time passes: it starts ticking at once rather than holding every
        # participant's clock for a grace. Not before it waits: a request counted as started may not
        # be queued yet, and would then leave a step late. (Counted before the coroutine is handed
        # over: the loop may run it before this thread goes on.)
        waits_before = self.link.vehicle_waits_started
        future = asyncio.run_coroutine_threadsafe(coro, self.runner.loop)
        started = time.monotonic()
        while not future.done() and time.monotonic() - started < IMMEDIATE_WALL_S:
            if self.link.waiting_for_vehicle(waits_before):
                break
            try:
                return future.result(0.001)
            except concurrent.futures.TimeoutError:
                pass
        if future.done():
            return future.result()
        while True:
            if timeout_s is not None and time.monotonic() - started > timeout_s:
                future.cancel()
                raise AutopilotTimeout(f"autopilot call still running after {timeout_s:.0f} s (wall)")
            # tick() lets time pass only once everything started is on its way (NotedClock._request), and
            # takes in all the vehicle said during the step (answers included) before the call
            # is looked at again, so that the number of ticks a call takes depends on the vehicle's
            # clock, not on how fast this machine is.
            answers, answered = self.link.answers_heard(), self.link.requests_answered
            self.tick()
            # An answer this step carried goes from the link's handler to the call on the link's loop:
            # wait until the call has taken it (it may go on to its next request at once), however long
            # this machine takes; a step without one has nothing to wait for.
            answer_deadline = time.monotonic() + ANSWER_WALL_S
            while (self.link.answers_heard() > answers and self.link.requests_answered == answered
                   and self.link.requests_unanswered() and not future.done() and time.monotonic() < answer_deadline):
                time.sleep(0.001)
            # The link's waits are event-driven: once the loop has run what this step's messages woke,
            # the call has either ended, started its next request, or waits for a later step.
            self.runner.settle()
            if future.done():
                return future.result()

    def tick(self) -> None:
        """Let mission time pass to the next instant of the agents' common grid of ``tick_s``, and take
        in everything the vehicle sent meanwhile (so that what the link does on it, such as the PX4
        setpoint stream, is done before the next time request, whatever this machine's speed)."""
        self.clock.sleep_until(next_grid_time(self.clock.now(), self.tick_s))
        self.take_in()

    def take_in(self) -> None:
        """Return once all the vehicle has sent so far went through MAVSDK and the link's loop acted on it.

        In lockstep the step's datagrams are in the link's socket before its grant arrives, so this
        waits for this machine, never for the vehicle (``AutopilotLink.input_taken_in``). On the wall
        clock the vehicle goes on without us, and there is no "everything so far" to wait for."""
        if not self.clock.gated:
            return
        if not self.link.wait_input_taken_in(INPUT_WALL_S):
            short = self.link.forget_untaken_input()
            log.warning("MAVLink messages %s received never reached the link within %.1f s (wall): "
                        "taken as dropped", short, INPUT_WALL_S)
        self.runner.settle()

    def call_now(self, coro, timeout_s: float = 10.0):
        """Run a link coroutine that needs no reply from the vehicle (no mission time passes)."""
        return self.runner.call(coro, timeout_s)

    def calibrate(self, same_clock: bool) -> None:
        """Learn the stream's period and phase, and (unless ``same_clock``) the offset of ``time_boot_ms``."""
        self.take_in()
        first = self.link.latest() or self.call(self.link.telemetry(timeout_s=60.0))
        second = self.call(self.link.telemetry(after_ms=first.time_boot_ms + 1, timeout_s=60.0))
        self._period_ms = max(1, second.time_boot_ms - first.time_boot_ms)
        self._phase_ms = second.time_boot_ms % self._period_ms
        if not same_clock:
            self.offset_ms = second.time_boot_ms - int(round(self.clock.now() * 1000.0))
        log.info("telemetry every %d ms (phase %d ms); time_boot_ms = mission clock + %d ms", self._period_ms,
                 self._phase_ms, self.offset_ms)

    def stamp_ms(self, t_s: float | None = None) -> int:
        t = self.clock.now() if t_s is None else t_s
        return int(math.floor(t * 1000.0 + 1e-6)) + self.offset_ms

    def sample(self) -> Telemetry:
        """Telemetry stamped at the current mission time (the last stream instant at or before it)."""
        want = self._grid_stamp_ms(self._period_ms, self._phase_ms) if self._period_ms else self.stamp_ms()
        arrived = self.link.sample_stamped(want)
        if arrived is not None:
            return arrived
        for _ in range(TELEMETRY_TRIES):
            try:
                return self.runner.call(self.link.telemetry(after_ms=want, timeout_s=TELEMETRY_WALL_S))
            except AutopilotTimeout:
                # Not produced yet (the stream's grid moved, or the vehicle has not stepped to now):
                # let one period of mission time pass and take the first sample after it. Said, because
                # the mission's timing then depends on this wait.
                log.info("no telemetry stamped %d ms within %.1f s (wall): one telemetry period passes", want,
                         TELEMETRY_WALL_S)
                self.clock.sleep(max(self._period_ms, 1) / 1000.0)
        raise AutopilotTimeout(f"no telemetry stamped at {want} ms (last: {self.link.latest()})")

    def _grid_stamp_ms(self, period_ms: int, phase_ms: int) -> int:
        """The stamp to wait for: the last instant of a stream's grid at or before the current time,
        less a few ms of slack (a stamp made by truncating float seconds may land a millisecond early)."""
        now = self.stamp_ms()
        return now - (now - phase_ms) % period_ms - min(STAMP_SLACK_MS, period_ms // 2)

    def ranges(self) -> ObstacleRanges:
        """The range readings of the last LiDAR instant at or before the current mission time.

        As with :meth:`sample`, the newest readings to arrive would depend on how fast datagrams
        travel on a loaded machine, and so would which moves the obstacle check suppresses."""
        if not self._range_period_ms:
            return self.link.obstacle_ranges()
        if self._range_phase_ms is None:
            newest = self.link.obstacle_ranges()
            if not newest.readings:
                return newest
            # Learnt without letting time pass: waiting for a second reading here would make the
            # number of clock ticks depend on how fast datagrams travel.
            self._range_phase_ms = newest.time_boot_ms % self._range_period_ms
            log.info("range sensors every %d ms (phase %d ms)", self._range_period_ms, self._range_phase_ms)
        want = self._grid_stamp_ms(self._range_period_ms, self._range_phase_ms)
        arrived = self.link.ranges_stamped(want)
        if arrived is not None:
            return arrived
        try:
            return self.runner.call(self.link.wait_ranges(after_ms=want, timeout_s=TELEMETRY_WALL_S))
        except AutopilotTimeout:
            log.info("no range readings stamped %d ms within %.1f s (wall): using the newest", want,
                     TELEMETRY_WALL_S)
            return self.link.obstacle_ranges()


@dataclass
class MoveOutcome:
    """What flying one command gave: times on the mission clock, displacements in NED metres."""

    start_s: float
    end_s: float
    commanded_ned: tuple[float, float, float]
    allowed_ned: tuple[float, float, float]
    reached: bool
    final: Telemetry
    suppressions: list[ObstacleCheck] = field(default_factory=list)

    @property
    def motion_s(self) -> float:
        return self.end_s - self.start_s

    @property
    def suppressed_m(self) -> float:
        return math.dist(self.commanded_ned, self.allowed_ned)


def _add(a, b):
    return tuple(x + y for x, y in zip(a, b))


def _sub(a, b):
    return tuple(x - y for x, y in zip(a, b))


def widen(readings, half_fov_deg: float):
    """Readings standing for at least ``half_fov_deg`` each side of their bearing.

    A LiDAR reports its beam (flight-sim's are 3 degrees wide); the paper's six of them guard 360
    degrees, so each stands for its 60-degree sector: an obstacle it sees may lie anywhere in it.
    """
    return [r if r.half_fov_deg >= half_fov_deg else r._replace(half_fov_deg=half_fov_deg) for r in readings]


def _ends_within(reading, remaining_ned, yaw_deg: float, safety_distance_m: float) -> bool:
    """Whether flying ``remaining_ned`` would end closer than sd_min to what ``reading`` sees.

    A goal that stops short of an obstacle by sd_min or more needs no cut, however fast the vehicle
    approaches it: the position controller brakes for its goal anyway.
    """
    if abs(reading.elevation_deg) > VERTICAL_ELEVATION_DEG:
        along = -remaining_ned[2] if reading.elevation_deg > 0 else remaining_ned[2]
    else:
        az = math.radians(yaw_deg + reading.bearing_deg)
        along = remaining_ned[0] * math.cos(az) + remaining_ned[1] * math.sin(az)
    return reading.distance_m - along < safety_distance_m


def stopping_distance_m(speed_m_s: float, brake_m_s2: float, latency_s: float) -> float:
    """How far the vehicle travels before it stands still: reaction at ``latency_s``, then braking."""
    return speed_m_s * latency_s + speed_m_s * speed_m_s / (2.0 * brake_m_s2)


def fly(vehicle: Vehicle, target_ned: tuple[float, float, float], yaw_deg: float, tilt_deg: float, *,
        safety_distance_m: float, time_limit_s: float, sector_half_fov_deg: float = 0.0, arrive_m: float = 0.5,
        arrive_yaw_deg: float = 5.0, settle_speed_m_s: float = 0.5, brake_m_s2: float = BRAKE_M_S2,
        brake_down_m_s2: float = BRAKE_DOWN_M_S2,
        lidar_period_s: float = 0.1, stop: Callable[[], bool] | None = None) -> MoveOutcome:
    """Fly to ``target_ned`` (local NED m) with heading ``yaw_deg`` and gimbal ``tilt_deg``.

    ``time_limit_s`` (mission clock) bounds the move: past it the vehicle holds where it is and the
    outcome says it did not reach its goal. ``sector_half_fov_deg`` widens each range reading to the
    sector its sensor guards (180 / number of LiDARs). Once ``stop()`` is true (looked at every tick)
    the vehicle holds where it is and the outcome says it did not reach its goal.
    """
    clock = vehicle.clock
    start_s = clock.now()
    s0 = vehicle.sample()
    commanded = _sub(target_ned, s0.position)
    yaw0 = s0.yaw_deg if math.isfinite(s0.yaw_deg) else yaw_deg
    first = check_motion(commanded, yaw0, widen(vehicle.ranges().readings, sector_half_fov_deg), safety_distance_m)
    suppressions = [first] if first.suppressed else []
    goal = _add(s0.position, first.allowed)
    if first.suppressed:
        log.info("obstacle within %.1f m: %.1f m of the commanded move suppressed (sensors %s)",
                 safety_distance_m, first.suppressed_m, [r.sensor_id for r in first.blocking])
    # The gimbal's ack is awaited only the first time (it says the manager took us as its controller);
    # after that the tilt goes out with the setpoint, and the move starts at once.
    vehicle.call(vehicle.link.set_gimbal(tilt_deg, wait=False))
    vehicle.call(vehicle.link.set_position_ned(*goal, yaw_deg))
    reached, sample = False, s0
    while True:
        vehicle.tick()
        sample = vehicle.sample()
        if not sample.armed:
            raise VehicleDown(f"the vehicle disarmed in flight, {sample.distance_to(*goal):.1f} m from its goal"
                              + vehicle.link.recent_status())
        speed = math.sqrt(sample.v_north_m_s ** 2 + sample.v_east_m_s ** 2 + sample.v_down_m_s ** 2)
        yaw_ok = not math.isfinite(sample.yaw_deg) or yaw_error_deg(sample.yaw_deg, yaw_deg) <= arrive_yaw_deg
        if sample.distance_to(*goal) <= arrive_m and yaw_ok and speed <= settle_speed_m_s:
            reached = True
            break
        if stop is not None and stop():
            vehicle.call(vehicle.link.hold())
            break
        if clock.now() - start_s > time_limit_s:
            log.warning("move not settled after %.1f s (%.1f m from its goal): holding where it is",
                        clock.now() - start_s, sample.distance_to(*goal))
            vehicle.call(vehicle.link.hold())
            break
        remaining = _sub(goal, sample.position)
        yaw_now = sample.yaw_deg if math.isfinite(sample.yaw_deg) else yaw_deg
        latency_s = vehicle.tick_s + lidar_period_s
        guard = safety_distance_m + stopping_distance_m(math.hypot(sample.v_north_m_s, sample.v_east_m_s),
                                                        brake_m_s2, latency_s)
        guard_vertical = safety_distance_m + stopping_distance_m(abs(sample.v_down_m_s), brake_down_m_s2, latency_s)
        # Widened after the cut (which does not depend on a reading's width): most readings are far.
        near = [r for r in vehicle.ranges().readings if _ends_within(r, remaining, yaw_now, safety_distance_m)]
        readings = widen(near, sector_half_fov_deg)
        check = check_motion(remaining, yaw_now, readings, guard, guard_vertical)
        if check.suppressed and check.suppressed_m > arrive_m:
            goal = _add(sample.position, check.allowed)
            suppressions.append(check)
            log.info("obstacle within %.1f m level / %.1f m below or above in flight (sd_min + stopping "
                     "distance): %.1f m of the remaining move suppressed (sensors %s)", guard, guard_vertical,
                     check.suppressed_m, [r.sensor_id for r in check.blocking])
            vehicle.call(vehicle.link.set_position_ned(*goal, yaw_deg))
    allowed = _sub(goal, s0.position)
    return MoveOutcome(start_s, clock.now(), commanded, allowed, reached, sample, suppressions)


def movement_time_limit_s(distance_m: float, speed_m_s: float, vertical_m: float, vertical_speed_m_s: float,
                          yaw_change_deg: float) -> float:
    """A generous bound on one move (mission clock): three times the straight-line time plus slack."""
    straight = distance_m / speed_m_s + abs(vertical_m) / vertical_speed_m_s
    turning = abs(yaw_change_deg) / 30.0
    return 3.0 * (straight + turning) + 10.0


__all__ = ["MoveOutcome", "NotedClock", "Vehicle", "fly", "movement_time_limit_s"]
