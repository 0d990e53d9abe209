//! Simulation tests: motion limits, the grid, protective stops, the state machines.

use hp_arm::{joints_from_deg, Arm, JointLimits, RobotModel, Tool};

use super::modes::{ProgramState, RobotMode, SafetyMode};
use super::*;

fn controller(model: RobotModel) -> Controller {
    Controller::new(&SimConfig::new(model)).unwrap()
}

/// Steps until `done` holds, at most `max` ticks; returns the events seen.
fn run_until(c: &mut Controller, max: usize, done: impl Fn(&Controller) -> bool) -> Vec<Event> {
    let mut events = Vec::new();
    for _ in 0..max {
        c.step();
        c.drain_events(&mut events);
        if done(c) {
            return events;
        }
    }
    panic!("condition not reached in {max} ticks; events {events:?}");
}

#[test]
fn movej_ends_on_the_grid_within_speed_limits() {
    let mut c = controller(RobotModel::Ur3e);
    let start = c.snapshot().actual_q;
    c.submit_script(
        "def go():\n  movej([-0.2123456, -2.3, -0.81, -1.5, 1.6, 2.3], a=1.4, v=0.5)\nend\n",
    );
    let mut max_qd: f64 = 0.0;
    let mut prev = c.snapshot();
    let mut events = Vec::new();
    for _ in 0..5000 {
        c.step();
        c.drain_events(&mut events);
        let s = c.snapshot();
        assert!(s.timestamp > prev.timestamp);
        for i in 0..6 {
            max_qd = max_qd.max(s.actual_qd[i].abs());
            // The position changes by at most v·dt per tick.
            assert!((s.actual_q[i] - prev.actual_q[i]).abs() <= 0.5 * s.period_s + 1e-12);
        }
        prev = s;
        if c.program_state() == ProgramState::Stopped {
            break;
        }
    }
    assert_eq!(events.first(), Some(&Event::ProgramStarted("go".into())));
    assert_eq!(events.last(), Some(&Event::ProgramStopped("go".into())));
    let q = c.snapshot().actual_q;
    assert!(c.resolution().is_on_grid(&q, 1e-12), "{q:?}");
    let expect = c
        .resolution()
        .quantize(&[-0.2123456, -2.3, -0.81, -1.5, 1.6, 2.3]);
    assert_eq!(q, expect);
    assert_ne!(q, start);
    assert!(max_qd <= 0.5 + 1e-9 && max_qd > 0.4, "peak speed {max_qd}");
    assert_eq!(c.snapshot().actual_qd, [0.0; 6]);
}

#[test]
fn grid_snap_at_one_degree() {
    let mut config = SimConfig::new(RobotModel::Ur3);
    config.resolution = hp_arm::Resolution::from_deg(1.0).unwrap();
    let mut c = Controller::new(&config).unwrap();
    c.submit_script("movej([d2r(-44.4), d2r(-135.6), d2r(-45), d2r(-90), d2r(90), d2r(135.49)])\n");
    run_until(&mut c, 2000, |c| c.program_state() == ProgramState::Stopped);
    let q = hp_arm::joints_to_deg(&c.snapshot().actual_q);
    let expect = [-44.0, -136.0, -45.0, -90.0, 90.0, 135.0];
    for i in 0..6 {
        assert!((q[i] - expect[i]).abs() < 1e-9, "{q:?}");
    }
}

#[test]
fn hardware_limit_gives_a_protective_stop() {
    let mut c = controller(RobotModel::Ur3e);
    c.teleport(joints_from_deg(&[355.0, -135.0, -45.0, -90.0, 90.0, 135.0]))
        .unwrap();
    c.submit_script("def over():\n  movej([d2r(370), -2.356, -0.785, -1.571, 1.571, 2.356])\n  textmsg(\"after\")\nend\n");
    let events = run_until(&mut c, 5000, |c| {
        c.safety_mode() == SafetyMode::ProtectiveStop
    });
    let s = c.snapshot();
    assert!(s.actual_q[0] <= 2.0 * std::f64::consts::PI + 1e-12);
    assert!(s.actual_q[0] > 359.0f64.to_radians());
    assert_eq!(s.actual_qd, [0.0; 6]);
    assert_eq!(s.program_state, ProgramState::Stopped);
    assert!(events.iter().any(|e| matches!(
        e,
        Event::Error {
            code: 153,
            level: ReportLevel::Warning,
            ..
        }
    )));
    assert!(events.contains(&Event::ProgramStopped("over".into())));
    assert!(
        !events.iter().any(|e| matches!(e, Event::Text(_))),
        "the program went on"
    );
    // Refused while stopped; unlock brings it back.
    c.submit_script("def again():\n  sync()\nend\n");
    let mut ev = Vec::new();
    c.drain_events(&mut ev);
    assert!(ev
        .iter()
        .any(|e| matches!(e, Event::Error { code: 211, .. })));
    c.unlock_protective_stop().unwrap();
    // Released a few hundred milliseconds later; programs are refused until then.
    assert_eq!(c.safety_mode(), SafetyMode::ProtectiveStop);
    c.submit_script("def early():\n  sync()\nend\n");
    let mut ev = Vec::new();
    c.drain_events(&mut ev);
    assert!(ev
        .iter()
        .any(|e| matches!(e, Event::Error { code: 211, .. })));
    let ticks = (crate::sim::UNLOCK_RELEASE_S / c.period_s()).ceil() as usize + 1;
    for _ in 0..ticks {
        c.step();
    }
    assert_eq!(c.safety_mode(), SafetyMode::Normal);
    assert_eq!(c.unlock_protective_stop(), Err(Refused::WrongState));
}

#[test]
fn power_brake_and_emergency_state_machine() {
    let mut config = SimConfig::new(RobotModel::Ur3);
    config.start_running = false;
    let mut c = Controller::new(&config).unwrap();
    assert_eq!(c.robot_mode(), RobotMode::PowerOff);
    assert_eq!(c.snapshot().robot_status_bits(), 0);
    c.submit_script("def p():\n  sync()\nend\n");
    let mut ev = Vec::new();
    c.drain_events(&mut ev);
    assert!(matches!(ev[..], [Event::Error { code: 211, .. }]), "{ev:?}");
    c.power_on().unwrap();
    assert_eq!(c.robot_mode(), RobotMode::Idle);
    c.brake_release().unwrap();
    assert_eq!(c.robot_mode(), RobotMode::Running);
    assert_eq!(c.snapshot().robot_status_bits(), 1);
    c.submit_script("def p():\n  while True:\n    sync()\n  end\nend\n");
    c.step();
    assert_eq!(c.snapshot().robot_status_bits(), 3);
    c.emergency_stop();
    assert_eq!(c.robot_mode(), RobotMode::PowerOff);
    assert_eq!(c.safety_mode(), SafetyMode::RobotEmergencyStop);
    assert_eq!(c.program_state(), ProgramState::Stopped);
    assert_eq!(c.power_on(), Err(Refused::WrongState));
    c.release_emergency_stop().unwrap();
    c.brake_release().unwrap();
    assert_eq!(c.robot_mode(), RobotMode::Running);
}

#[test]
fn not_in_remote_control_refuses_programs_with_c210() {
    let mut c = controller(RobotModel::Ur3e);
    c.set_remote_control(false);
    c.submit_script("def p():\n  movej([0, 0, 0, 0, 0, 0])\nend\n");
    let mut ev = Vec::new();
    c.drain_events(&mut ev);
    assert!(matches!(ev[..], [Event::Error { code: 210, .. }]));
    assert_eq!(c.program_state(), ProgramState::Stopped);
}

#[test]
fn a_new_program_replaces_the_running_one() {
    let mut c = controller(RobotModel::Ur3e);
    c.submit_script("def first():\n  while True:\n    sync()\n  end\nend\n");
    c.step();
    c.submit_script("def second():\n  write_output_integer_register(30, 7)\nend\n");
    let events = run_until(&mut c, 10, |c| c.program_state() == ProgramState::Stopped);
    let mut all = events;
    all.insert(0, Event::ProgramStarted("first".into()));
    assert_eq!(c.snapshot().registers.output_int[30], 7);
    assert!(all.contains(&Event::ProgramStopped("first".into())));
    assert_eq!(all.last(), Some(&Event::ProgramStopped("second".into())));
}

#[test]
fn runtime_errors_become_exceptions_with_line_and_column() {
    let mut c = controller(RobotModel::Ur3e);
    c.submit_script("def bad():\n  x = 1\n  textmsg(\"a\")\n  y = x + [1]\nend\n");
    let events = run_until(&mut c, 10, |c| c.program_state() == ProgramState::Stopped);
    let exc = events
        .iter()
        .find_map(|e| match e {
            Event::RuntimeException { line, column, text } => Some((*line, *column, text.clone())),
            _ => None,
        })
        .unwrap();
    assert_eq!((exc.0, exc.1), (4, 9));
    assert!(exc.2.starts_with("type_error"), "{}", exc.2);
    // A syntax error never starts.
    c.submit_script("def worse():\n  x = (1\nend\n");
    let mut ev = Vec::new();
    c.drain_events(&mut ev);
    assert!(
        matches!(&ev[..], [Event::RuntimeException { line: 3, .. }]),
        "{ev:?}"
    );
}

#[test]
fn timestamp_starts_above_40_s_and_counts_ticks() {
    let mut c = controller(RobotModel::Ur3);
    let t0 = c.snapshot().timestamp;
    assert!(t0 > 40.0);
    for _ in 0..125 {
        c.step();
    }
    assert!((c.snapshot().timestamp - t0 - 1.0).abs() < 1e-9);
    assert_eq!(c.snapshot().tick, 125);
}

#[test]
fn true_kinematics_differ_from_nominal_like_a_factory_calibration() {
    let c = controller(RobotModel::Ur3);
    let nominal = Arm::new(c.nominal_dh(), Tool::flange());
    let truth = Arm::new(c.true_dh(), Tool::flange());
    let limits = JointLimits::working_range();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(7);
    let n = 500;
    let mut sum = 0.0;
    for _ in 0..n {
        let q = hp_arm::sample_configuration(&mut rng, &limits);
        sum += (truth.flange_position(&q) - nominal.flange_position(&q)).norm();
    }
    let mean = sum / n as f64;
    assert!(mean > 0.6e-3 && mean < 1.5e-3, "mean flange error {mean}");
    // Same seed, same arm.
    assert_eq!(controller(RobotModel::Ur3).true_dh(), c.true_dh());
}

#[test]
fn repeatability_noise_is_hidden_from_the_encoders_and_bounded() {
    let mut c = controller(RobotModel::Ur3);
    let mut seen_nonzero = false;
    for k in 0..5 {
        let a = -40.0 - 2.0 * k as f64;
        c.submit_script(&format!(
            "movej([d2r({a}), d2r(-130), d2r(-50), d2r(-90), d2r(90), d2r(135)], a=3, v=2)\n"
        ));
        run_until(&mut c, 2000, |c| c.program_state() == ProgramState::Stopped);
        let t = c.truth();
        let nominal_tip = c.true_arm().tip_position(&t.q);
        let err = (t.tip - nominal_tip).norm();
        assert!(err <= 1e-4 + 1e-9, "tip effect {err}");
        seen_nonzero |= err > 1e-7;
        assert_eq!(t.q, c.snapshot().actual_q);
    }
    assert!(seen_nonzero);
}

#[test]
fn pause_and_play_resume_the_move() {
    let mut c = controller(RobotModel::Ur3e);
    c.submit_script("def p():\n  movej([-1.0, -2.3, -0.8, -1.5, 1.6, 2.3], a=1, v=0.3)\n  write_output_integer_register(24, 1)\nend\n");
    for _ in 0..200 {
        c.step();
    }
    c.pause().unwrap();
    assert_eq!(c.program_state(), ProgramState::Paused);
    for _ in 0..1000 {
        c.step();
    }
    assert_eq!(c.snapshot().actual_qd, [0.0; 6]);
    assert_eq!(c.snapshot().registers.output_int[24], 0);
    c.play().unwrap();
    run_until(&mut c, 10_000, |c| {
        c.program_state() == ProgramState::Stopped
    });
    assert_eq!(c.snapshot().registers.output_int[24], 1);
    let expect = c.resolution().quantize(&[-1.0, -2.3, -0.8, -1.5, 1.6, 2.3]);
    assert_eq!(c.snapshot().actual_q, expect);
}

#[test]
fn secondary_programs_run_beside_and_cannot_move() {
    let mut c = controller(RobotModel::Ur3e);
    c.submit_script("sec s():\n  write_output_integer_register(25, 5)\nend\n");
    c.step();
    assert_eq!(c.snapshot().registers.output_int[25], 5);
    c.submit_script("sec s():\n  movej([0, 0, 0, 0, 0, 0])\nend\n");
    let mut ev = Vec::new();
    c.step();
    c.drain_events(&mut ev);
    assert!(
        matches!(&ev[..], [Event::RuntimeException { line: 2, .. }]),
        "{ev:?}"
    );
}

#[test]
fn tcp_pose_follows_set_tcp() {
    let mut c = controller(RobotModel::Ur3);
    let before = c.snapshot().actual_tcp_pose;
    c.submit_script("set_tcp(p[0, 0, 0.1, 0, 0, 0])\n");
    c.step();
    c.step();
    let after = c.snapshot().actual_tcp_pose;
    let d = ((after[0] - before[0]).powi(2)
        + (after[1] - before[1]).powi(2)
        + (after[2] - before[2]).powi(2))
    .sqrt();
    assert!((d - 0.1).abs() < 1e-9, "{d}");
    assert_eq!(c.snapshot().tcp_offset[2], 0.1);
}

/// Ticks until the program ends; returns the ticks taken and the lowest base speed seen
/// between the first and the last tick it cruised at 0.4 rad/s or more.
fn run_program(c: &mut Controller, script: &str) -> (usize, f64) {
    c.submit_script(script);
    let mut ticks = 0;
    let mut speeds = Vec::new();
    let mut events = Vec::new();
    for _ in 0..20_000 {
        c.step();
        c.drain_events(&mut events);
        ticks += 1;
        speeds.push(c.snapshot().actual_qd[0].abs());
        if events.contains(&Event::ProgramStopped("p".into())) {
            break;
        }
    }
    let first = speeds.iter().position(|v| *v > 0.4).unwrap_or(0);
    let last = speeds.iter().rposition(|v| *v > 0.4).unwrap_or(0);
    let slowest = speeds[first..=last]
        .iter()
        .cloned()
        .fold(f64::INFINITY, f64::min);
    (ticks, slowest)
}

#[test]
fn movej_with_a_blend_radius_passes_its_waypoint_without_stopping() {
    // The same straight joint path in three legs: stopping at each waypoint, then blended.
    let legs = |r: f64| {
        format!(
            "def p():\n  movej([-0.7, -2.3, -0.8, -1.5, 1.6, 2.3], a=1, v=0.5, r={r})\n  \
             movej([-0.4, -2.3, -0.8, -1.5, 1.6, 2.3], a=1, v=0.5, r={r})\n  \
             movej([-0.1, -2.3, -0.8, -1.5, 1.6, 2.3], a=1, v=0.5)\nend\n"
        )
    };
    let mut stopping = controller(RobotModel::Ur3e);
    stopping.submit_script("def p():\n  movej([-1.0, -2.3, -0.8, -1.5, 1.6, 2.3])\nend\n");
    run_until(&mut stopping, 20_000, |c| {
        c.program_state() == ProgramState::Stopped
    });
    let mut blended = controller(RobotModel::Ur3e);
    blended.submit_script("def p():\n  movej([-1.0, -2.3, -0.8, -1.5, 1.6, 2.3])\nend\n");
    run_until(&mut blended, 20_000, |c| {
        c.program_state() == ProgramState::Stopped
    });
    let (t_stop, slowest_stop) = run_program(&mut stopping, &legs(0.0));
    let (t_blend, slowest_blend) = run_program(&mut blended, &legs(0.01));
    assert!(
        slowest_stop < 1e-3,
        "the legs without a blend stop: {slowest_stop}"
    );
    // Collinear legs at one speed: the blend keeps the cruise speed through the waypoints.
    assert!(
        slowest_blend > 0.4,
        "slowest {slowest_blend} rad/s between the legs"
    );
    // 0.9 rad at 0.5 rad/s and 1 rad/s²: 2.3 s as one move; three legs that stop, 3.3 s.
    let period = blended.snapshot().period_s;
    let (blend_s, stop_s) = (t_blend as f64 * period, t_stop as f64 * period);
    assert!((blend_s - 2.3).abs() < 0.05, "{blend_s} s");
    assert!((stop_s - 3.3).abs() < 0.05, "{stop_s} s");
    let goal = blended
        .resolution()
        .quantize(&[-0.1, -2.3, -0.8, -1.5, 1.6, 2.3]);
    assert_eq!(blended.snapshot().actual_q, goal);
}
