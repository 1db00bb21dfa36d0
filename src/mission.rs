//! The scene's mission flown as a ground-control station would: configure, arm, take off,
//! then each step in turn, by commands to the flight controller.
//!
//! Decisions depend only on sim time and the true state, never on when a telemetry message
//! happened to arrive, so a run with the stand-in is repeatable. (Acknowledgements are
//! checked by the run loop, for errors only.) Goto and yaw steps move the set-point at the
//! step's speed, so every flight controller flies them at the same pace.

use nalgebra::Vector3;
use scenes::MissionStep;

/// A command for the flight controller, in the world frame (ENU, yaw from east, CCW).
#[derive(Debug, Clone, PartialEq)]
pub enum FcCommand {
    /// Switch to GUIDED (position targets) mode.
    Guided,
    Arm,
    /// Climb to `altitude` m above the take-off point.
    Takeoff {
        altitude: f32,
    },
    /// Hold this position and heading.
    Target {
        position: Vector3<f64>,
        yaw: f64,
    },
    /// Switch to LAND mode.
    Land,
}

/// When the mission arms: time for the flight controller's estimator to take the external
/// navigation that flows from t = 0.
pub const ARM_AT_S: f64 = 1.5;
/// Waiting for a flight controller that is not ready yet (ArduPilot's EKF takes seconds to
/// align), arming is retried this often.
const ARM_RETRY_S: f64 = 1.0;
/// Set-points are resent at this rate while moving (and once a second while holding).
const TARGET_PERIOD_S: f64 = 0.1;
/// A goto ends when the true position is this close to its end…
const ARRIVED_M: f64 = 0.15;
/// …or this long after its set-point arrived, wherever the drone truly is: the flight
/// controller flies to where it believes the point is, and a drifting estimate never takes the
/// drone within [`ARRIVED_M`] of it. (A script flying a real drone waits a settling time; it
/// cannot see the truth.) The miss is recorded. Yaw steps likewise.
const SETTLE_S: f64 = 3.0;
/// A take-off that does not reach its altitude in this long moves on anyway; the metrics then
/// show why.
const STEP_SLACK_S: f64 = 15.0;

/// How a goto or yaw step ended.
#[derive(Debug, Clone, PartialEq)]
pub struct StepEnd {
    /// Index of the step in the mission.
    pub index: usize,
    /// Sim time it ended, s.
    pub at: f64,
    /// The goal was truly reached (the drone within [`ARRIVED_M`], or the heading within
    /// 3°), not just waited for.
    pub reached: bool,
    /// A goto's true distance from its end when it ended, m.
    pub miss_m: Option<f64>,
}

#[derive(Debug, Clone, PartialEq)]
enum Phase {
    Preflight,
    Step {
        index: usize,
        started: f64,
        from: Vector3<f64>,
        from_yaw: f64,
    },
    Done,
}

/// The mission as a state machine, advanced every control tick.
#[derive(Debug, Clone)]
pub struct Mission {
    steps: Vec<MissionStep>,
    phase: Phase,
    /// The set-point now (ENU) and heading.
    setpoint: Vector3<f64>,
    yaw: f64,
    last_target_sent: f64,
    holding: bool,
    landed_at: Option<f64>,
    /// `Some` when the mission waits for the flight controller to report itself armed
    /// before it flies (see [`Mission::wait_for_armed`]).
    gate: Option<ArmGate>,
    /// How each goto and yaw step so far ended.
    ends: Vec<StepEnd>,
    /// Mission time = sim time − `offset`: the time the flight controller took to arm beyond
    /// [`ARM_AT_S`], so step times keep their meaning.
    offset: f64,
}

#[derive(Debug, Clone, PartialEq)]
struct ArmGate {
    armed: bool,
    next_try: f64,
}

impl Mission {
    pub fn new(steps: &[MissionStep]) -> Mission {
        Mission {
            steps: steps.to_vec(),
            phase: Phase::Preflight,
            setpoint: Vector3::zeros(),
            yaw: 0.0,
            last_target_sent: f64::NEG_INFINITY,
            holding: false,
            landed_at: None,
            gate: None,
            ends: Vec::new(),
            offset: 0.0,
        }
    }

    /// How each goto and yaw step flown so far ended.
    pub fn step_ends(&self) -> &[StepEnd] {
        &self.ends
    }

    /// Arm when the flight controller can, not at a fixed time: from [`ARM_AT_S`] the
    /// mission asks again every second until [`set_armed`](Self::set_armed) says it is armed,
    /// then flies with its clock started at that moment. For ArduPilot, whose readiness
    /// depends on its own start-up; the stand-in is ready at a fixed sim time, and a run
    /// with it stays independent of when telemetry arrives.
    pub fn wait_for_armed(mut self) -> Mission {
        self.gate = Some(ArmGate {
            armed: false,
            next_try: ARM_AT_S,
        });
        self
    }

    /// The flight controller's armed state, as its last HEARTBEAT said.
    pub fn set_armed(&mut self, armed: bool) {
        if let Some(g) = self.gate.as_mut() {
            g.armed = armed;
        }
    }

    /// How much later than planned the mission started, s (0 unless it waited to arm).
    pub fn clock_offset(&self) -> f64 {
        self.offset
    }

    /// The hold set-point while a hold step (or the hover after a take-off) is in force.
    pub fn hold_setpoint(&self) -> Option<Vector3<f64>> {
        self.holding.then_some(self.setpoint)
    }

    /// The index of the step being flown, if any.
    pub fn step_index(&self) -> Option<usize> {
        match self.phase {
            Phase::Step { index, .. } => Some(index),
            _ => None,
        }
    }

    pub fn is_done(&self) -> bool {
        self.phase == Phase::Done
    }

    /// Sim time the drone touched down after a land step, if it did.
    pub fn landed_at(&self) -> Option<f64> {
        self.landed_at.map(|l| l + self.offset)
    }

    /// Advance to sim time `t` with the true position and heading; returns the commands to
    /// send now.
    pub fn update(&mut self, t: f64, position: Vector3<f64>, yaw: f64) -> Vec<FcCommand> {
        let mut out = Vec::new();
        if self.phase == Phase::Preflight
            && let Some(g) = self.gate.as_mut()
        {
            if !g.armed {
                if t >= g.next_try {
                    g.next_try = t + ARM_RETRY_S;
                    out.push(FcCommand::Guided);
                    out.push(FcCommand::Arm);
                }
                return out;
            }
            self.offset = (t - ARM_AT_S).max(0.0);
            self.gate = None;
        }
        let t = t - self.offset;
        loop {
            match self.phase.clone() {
                Phase::Preflight => {
                    if t < ARM_AT_S {
                        return out;
                    }
                    self.setpoint = position;
                    self.yaw = yaw;
                    out.push(FcCommand::Guided);
                    out.push(FcCommand::Arm);
                    self.start(0, t, position, yaw, &mut out);
                }
                Phase::Done => return out,
                Phase::Step {
                    index,
                    started,
                    from,
                    from_yaw,
                } => {
                    let step = self.steps[index].clone();
                    let elapsed = t - started;
                    let mut end = None;
                    let finished = match step {
                        MissionStep::Takeoff { altitude, .. } => {
                            (position.z - altitude as f64).abs() < 0.1 || elapsed > STEP_SLACK_S
                        }
                        MissionStep::Hold { duration, .. } => elapsed >= duration,
                        MissionStep::Goto {
                            position: to,
                            speed,
                            ..
                        } => {
                            let to = Vector3::new(to[0] as f64, to[1] as f64, to[2] as f64);
                            let length = (to - from).norm();
                            let s = (elapsed * speed as f64).min(length);
                            self.setpoint = if length > 0.0 {
                                from + (to - from) * (s / length)
                            } else {
                                to
                            };
                            let miss = (position - to).norm();
                            let reached = s >= length && miss < ARRIVED_M;
                            let done = reached || elapsed > length / speed as f64 + SETTLE_S;
                            end = done.then_some((reached, Some(miss)));
                            done
                        }
                        MissionStep::Yaw {
                            yaw_deg, rate_deg, ..
                        } => {
                            let goal = (yaw_deg as f64).to_radians();
                            let turn = wrap(goal - from_yaw);
                            let swept = (elapsed * (rate_deg as f64).to_radians()).min(turn.abs());
                            self.yaw = wrap(from_yaw + swept * turn.signum());
                            let reached = swept >= turn.abs() && wrap(yaw - goal).abs() < 0.05;
                            let done = reached
                                || elapsed > turn.abs() / (rate_deg as f64).to_radians() + SETTLE_S;
                            end = done.then_some((reached, None));
                            done
                        }
                        MissionStep::Land { .. } => {
                            let down = position.z < 0.05;
                            if down && self.landed_at.is_none() {
                                self.landed_at = Some(t);
                            }
                            down && elapsed > 1.0
                        }
                    };
                    let moving = matches!(step, MissionStep::Goto { .. } | MissionStep::Yaw { .. });
                    let period = if moving { TARGET_PERIOD_S } else { 1.0 };
                    let guided =
                        !matches!(step, MissionStep::Land { .. } | MissionStep::Takeoff { .. });
                    if guided && t - self.last_target_sent >= period - 1e-9 {
                        out.push(self.target());
                        self.last_target_sent = t;
                    }
                    if !finished {
                        return out;
                    }
                    if let Some((reached, miss_m)) = end
                        && self.ends.last().is_none_or(|e| e.index != index)
                    {
                        self.ends.push(StepEnd {
                            index,
                            at: t + self.offset,
                            reached,
                            miss_m,
                        });
                    }
                    if index + 1 >= self.steps.len() {
                        self.phase = Phase::Done;
                        return out;
                    }
                    let next_at = self.steps[index + 1].at();
                    if next_at.is_some_and(|at| t < at) {
                        return out; // wait, holding the current set-point
                    }
                    self.start(index + 1, t, position, yaw, &mut out);
                }
            }
        }
    }

    fn target(&self) -> FcCommand {
        FcCommand::Target {
            position: self.setpoint,
            yaw: self.yaw,
        }
    }

    fn start(
        &mut self,
        index: usize,
        t: f64,
        position: Vector3<f64>,
        yaw: f64,
        out: &mut Vec<FcCommand>,
    ) {
        let step = &self.steps[index];
        // Segments start from the set-point, not the true position: drift is what we measure.
        let from = if index == 0 { position } else { self.setpoint };
        let from_yaw = if index == 0 { yaw } else { self.yaw };
        self.holding = false;
        match step {
            MissionStep::Takeoff { altitude, .. } => {
                self.setpoint = Vector3::new(position.x, position.y, *altitude as f64);
                out.push(FcCommand::Takeoff {
                    altitude: *altitude,
                });
            }
            MissionStep::Hold { .. } => {
                self.holding = true;
                out.push(self.target());
                self.last_target_sent = t;
            }
            MissionStep::Goto { .. } | MissionStep::Yaw { .. } => {}
            MissionStep::Land { .. } => out.push(FcCommand::Land),
        }
        self.phase = Phase::Step {
            index,
            started: t,
            from,
            from_yaw,
        };
    }
}

fn wrap(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    (a + std::f64::consts::PI).rem_euclid(tau) - std::f64::consts::PI
}

#[cfg(test)]
mod tests {
    use super::*;

    fn steps(toml: &str) -> Vec<MissionStep> {
        #[derive(serde::Deserialize)]
        struct M {
            mission: Vec<MissionStep>,
        }
        toml::from_str::<M>(toml).unwrap().mission
    }

    /// Fly the mission with a perfect vehicle that is always at its set-point.
    fn fly(m: &mut Mission, until: f64) -> Vec<(f64, FcCommand)> {
        let mut pos = Vector3::zeros();
        let mut yaw = 0.0;
        let mut log = Vec::new();
        let mut t = 0.0;
        while t <= until {
            for c in m.update(t, pos, yaw) {
                match &c {
                    FcCommand::Takeoff { altitude } => pos.z = *altitude as f64,
                    FcCommand::Target { position, yaw: y } => {
                        pos = *position;
                        yaw = *y;
                    }
                    FcCommand::Land => pos.z = 0.0,
                    _ => {}
                }
                log.push((t, c));
            }
            t += 0.01;
        }
        log
    }

    #[test]
    fn takeoff_hold_land_in_order_with_the_hold_setpoint_above_the_start() {
        let mut m = Mission::new(&steps(
            r#"
[[mission]]
action = "takeoff"
altitude = 1.2
[[mission]]
action = "hold"
duration = 3.0
[[mission]]
action = "land"
"#,
        ));
        let log = fly(&mut m, 2.0);
        let kinds: Vec<_> = log.iter().map(|(_, c)| std::mem::discriminant(c)).collect();
        assert_eq!(kinds[0], std::mem::discriminant(&FcCommand::Guided));
        assert_eq!(kinds[1], std::mem::discriminant(&FcCommand::Arm));
        assert!(
            log.iter()
                .any(|(t, c)| *c == FcCommand::Takeoff { altitude: 1.2 } && *t >= ARM_AT_S)
        );
        assert_eq!(
            m.hold_setpoint(),
            Some(Vector3::new(0.0, 0.0, 1.2f32 as f64))
        );
        let rest = fly(&mut m, 10.0);
        assert!(rest.iter().any(|(_, c)| *c == FcCommand::Land));
        assert!(m.is_done());
        assert_eq!(m.hold_setpoint(), None);
    }

    #[test]
    fn a_gated_mission_retries_arming_and_keeps_its_step_times_after_arming_late() {
        let plan = steps(
            r#"
[[mission]]
action = "takeoff"
altitude = 1.0
[[mission]]
action = "hold"
duration = 2.0
[[mission]]
action = "land"
at = 8.0
"#,
        );
        let mut m = Mission::new(&plan).wait_for_armed();
        let before = fly(&mut m, 10.0);
        let arms: Vec<f64> = before
            .iter()
            .filter(|(_, c)| *c == FcCommand::Arm)
            .map(|(t, _)| *t)
            .collect();
        assert!(arms.len() >= 8, "arming is retried each second: {arms:?}");
        assert!(
            arms.windows(2)
                .all(|w| (w[1] - w[0] - ARM_RETRY_S).abs() < 0.02)
        );
        assert!(
            !before
                .iter()
                .any(|(_, c)| matches!(c, FcCommand::Takeoff { .. }))
        );
        // Armed at t = 20.5 s: the mission runs 19 s late, its `at = 8` land at 27 s.
        m.set_armed(true);
        let mut pos = Vector3::zeros();
        let mut land_at = None;
        let mut t = 20.5;
        while t < 40.0 {
            for c in m.update(t, pos, 0.0) {
                match c {
                    FcCommand::Takeoff { altitude } => pos.z = altitude as f64,
                    FcCommand::Land => {
                        pos.z = 0.0;
                        land_at.get_or_insert(t);
                    }
                    _ => {}
                }
            }
            t += 0.01;
        }
        assert!((m.clock_offset() - 19.0).abs() < 1e-9);
        let land_at = land_at.expect("the land step ran");
        assert!((land_at - 27.0).abs() < 0.02, "land at {land_at}");
        assert!(m.landed_at().is_some_and(|l| l >= land_at));
    }

    #[test]
    fn goto_moves_the_setpoint_at_the_step_speed() {
        let mut m = Mission::new(&steps(
            r#"
[[mission]]
action = "takeoff"
altitude = 1.0
[[mission]]
action = "goto"
position = [2.0, 0.0, 1.0]
speed = 0.5
"#,
        ));
        let log = fly(&mut m, 8.0);
        let targets: Vec<(f64, f64)> = log
            .iter()
            .filter_map(|(t, c)| match c {
                FcCommand::Target { position, .. } => Some((*t, position.x)),
                _ => None,
            })
            .collect();
        // Over the goto the set-point advances 0.5 m per second.
        let (t0, x0) = targets[1];
        let (t1, x1) = targets[11];
        assert!(((x1 - x0) / (t1 - t0) - 0.5).abs() < 0.02, "{targets:?}");
        assert!((targets.last().unwrap().1 - 2.0).abs() < 1e-9);
    }

    #[test]
    fn yaw_takes_the_short_way_round() {
        let mut m = Mission::new(&steps(
            r#"
[[mission]]
action = "takeoff"
altitude = 1.0
[[mission]]
action = "yaw"
yaw_deg = -90.0
rate_deg = 90.0
"#,
        ));
        let log = fly(&mut m, 6.0);
        let yaws: Vec<f64> = log
            .iter()
            .filter_map(|(_, c)| match c {
                FcCommand::Target { yaw, .. } => Some(*yaw),
                _ => None,
            })
            .collect();
        assert!(yaws.iter().all(|y| *y <= 1e-9), "turns clockwise: {yaws:?}");
        assert!((yaws.last().unwrap() + std::f64::consts::FRAC_PI_2).abs() < 1e-6);
    }

    #[test]
    fn a_goto_the_drone_never_truly_reaches_moves_on_after_settling_and_records_the_miss() {
        // The vehicle flies where it believes the set-point is, 0.3 m off in y (a drifted
        // estimate): the goto ends SETTLE_S after its set-point arrived, marked not reached.
        let mut m = Mission::new(&steps(
            r#"
[[mission]]
action = "takeoff"
altitude = 1.0
[[mission]]
action = "goto"
position = [1.0, 0.0, 1.0]
speed = 1.0
[[mission]]
action = "goto"
position = [1.0, 1.0, 1.0]
speed = 1.0
"#,
        ));
        let off = Vector3::new(0.0, 0.3, 0.0);
        let mut pos = Vector3::zeros();
        let mut second_started = None;
        let mut t = 0.0;
        while t < 20.0 {
            for c in m.update(t, pos, 0.0) {
                match c {
                    FcCommand::Takeoff { altitude } => pos.z = altitude as f64,
                    FcCommand::Target { position, .. } => pos = position + off,
                    _ => {}
                }
            }
            if second_started.is_none() && m.step_index() == Some(2) {
                second_started = Some(t);
            }
            t += 0.01;
        }
        let ends = m.step_ends();
        assert_eq!(ends.len(), 2, "{ends:?}");
        let first = &ends[0];
        assert!(!first.reached);
        assert!((first.miss_m.unwrap() - 0.3).abs() < 1e-6, "{first:?}");
        // Armed at ARM_AT_S, the take-off ends at once (the vehicle jumps to altitude), then
        // 1 s of set-point travel and the settling time; not the 15 s slack a take-off gets.
        let started = second_started.expect("the second goto started");
        assert!(
            (started - (ARM_AT_S + 1.0 + SETTLE_S)).abs() < 0.05,
            "second goto started at {started} s"
        );
        // The vehicle ends 0.3 m beyond the second goto's end, so it too is unreached.
        assert!(!ends[1].reached);
    }
}
