//! Simulation tests of what ur_rtde's control script uses: movel, speedj, servoj, the stops,
//! inverse kinematics, protective_stop and the RTDE watchdog.

use hp_arm::RobotModel;

use super::modes::{ProgramState, SafetyMode};
use super::*;

fn controller() -> Controller {
    Controller::new(&SimConfig::new(RobotModel::Ur3e)).unwrap()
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

fn stopped(c: &Controller) -> bool {
    c.program_state() == ProgramState::Stopped
}

fn pose_literal(p: &[f64; 6]) -> String {
    format!(
        "p[{}, {}, {}, {}, {}, {}]",
        p[0], p[1], p[2], p[3], p[4], p[5]
    )
}

#[test]
fn movel_keeps_the_tool_on_its_line_and_ends_on_the_grid() {
    let mut c = controller();
    let start = c.snapshot().actual_tcp_pose;
    let mut goal = start;
    goal[0] += 0.04;
    goal[2] -= 0.03;
    c.submit_script(&format!(
        "def l():\n  movel({}, a=0.5, v=0.1)\nend\n",
        pose_literal(&goal)
    ));
    let a = nalgebra::Vector3::new(start[0], start[1], start[2]);
    let b = nalgebra::Vector3::new(goal[0], goal[1], goal[2]);
    let dir = (b - a).normalize();
    let mut worst: f64 = 0.0;
    let mut events = Vec::new();
    for _ in 0..10_000 {
        c.step();
        c.drain_events(&mut events);
        let p = c.snapshot().actual_tcp_pose;
        let d = nalgebra::Vector3::new(p[0], p[1], p[2]) - a;
        worst = worst.max((d - dir * d.dot(&dir)).norm());
        if stopped(&c) {
            break;
        }
    }
    assert_eq!(
        events.last(),
        Some(&Event::ProgramStopped("l".into())),
        "{events:?}"
    );
    // On the line to a micrometre while moving; the last tick snaps onto the joint grid.
    assert!(worst < 1e-4, "left the line by {worst} m");
    let s = c.snapshot();
    assert!(c.resolution().is_on_grid(&s.actual_q, 1e-12));
    let end = nalgebra::Vector3::new(
        s.actual_tcp_pose[0],
        s.actual_tcp_pose[1],
        s.actual_tcp_pose[2],
    );
    assert!(
        (end - b).norm() < 2e-4,
        "{} m from the goal",
        (end - b).norm()
    );
}

#[test]
fn speedj_then_stopj_comes_to_rest_on_the_grid() {
    let mut c = controller();
    let q0 = c.snapshot().actual_q;
    c.submit_script(
        "def s():\n  speedj([0.3, 0, 0, 0, 0, -0.2], a=1.0, t=0.5)\n  stopj(2.0)\nend\n",
    );
    run_until(&mut c, 2000, stopped);
    let s = c.snapshot();
    assert_eq!(s.actual_qd, [0.0; 6]);
    assert!(c.resolution().is_on_grid(&s.actual_q, 1e-12));
    // 0.3 rad/s reached after 0.3 s, held to 0.5 s, then 0.15 s of braking.
    let moved = s.actual_q[0] - q0[0];
    assert!(moved > 0.09 && moved < 0.16, "{moved}");
    assert!(s.actual_q[5] < q0[5]);
}

#[test]
fn servoj_follows_a_streamed_target_and_stays_on_the_grid_at_rest() {
    let mut c = controller();
    let q0 = c.snapshot().actual_q;
    let mut goal = q0;
    goal[1] += 0.05;
    let q = goal.map(|v| v.to_string()).join(", ");
    c.submit_script(&format!(
        "def sv():\n  i = 0\n  while i < 500:\n    servoj([{q}], t=0.002, lookahead_time=0.05, gain=500)\n    i = i + 1\n  end\n  stopj(4)\nend\n"
    ));
    run_until(&mut c, 5000, stopped);
    let s = c.snapshot();
    assert_eq!(s.actual_q, c.resolution().quantize(&goal));
}

#[test]
fn get_inverse_kin_finds_the_pose_of_the_current_joints_again() {
    let mut c = controller();
    let q = c.snapshot().actual_q;
    c.submit_script(
        "def ik():\n  set_tcp(p[0, 0, 0.1, 0, 0, 0])\n  x = get_forward_kin()\n  q = get_inverse_kin(pose_trans(x, p[0.01, 0, 0, 0, 0, 0]))\n  y = get_forward_kin(q)\n  textmsg(pose_dist(y, pose_trans(x, p[0.01, 0, 0, 0, 0, 0])))\n  textmsg(norm([q[0] - get_actual_joint_positions()[0], q[1] - get_actual_joint_positions()[1]]))\nend\n",
    );
    let events = run_until(&mut c, 100, stopped);
    let texts: Vec<f64> = events
        .iter()
        .filter_map(|e| match e {
            Event::Text(t) => t.parse().ok(),
            _ => None,
        })
        .collect();
    assert_eq!(texts.len(), 2, "{events:?}");
    assert!(texts[0] < 1e-6, "IK pose error {} m", texts[0]);
    assert!(texts[1] < 0.1, "not the solution near {q:?}");
}

#[test]
fn protective_stop_from_a_program_ends_it() {
    let mut c = controller();
    c.submit_script("def ps():\n  protective_stop()\n  textmsg(\"after\")\nend\n");
    let events = run_until(&mut c, 10, stopped);
    assert_eq!(c.safety_mode(), SafetyMode::ProtectiveStop);
    assert!(!events.iter().any(|e| *e == Event::Text("after".into())));
}

#[test]
fn the_rtde_watchdog_stops_a_program_whose_input_goes_stale() {
    let mut c = controller();
    c.submit_script(
        "def w():\n  rtde_set_watchdog(\"input_int_register_0\", 10, \"stop\")\n  while True:\n    sync()\n  end\nend\n",
    );
    // Fed at 50 Hz for 0.5 s: the program runs on.
    for i in 0..250 {
        c.step();
        if i % 10 == 0 {
            c.note_input_int(0);
        }
    }
    assert_eq!(c.program_state(), ProgramState::Playing);
    // Not fed (last at tick 240 of 250): stopped once 0.1 s (50 ticks at 500 Hz) have
    // passed since, with an error message.
    let mut events = Vec::new();
    let mut ticks = 0;
    while c.program_state() == ProgramState::Playing {
        c.step();
        c.drain_events(&mut events);
        ticks += 1;
        assert!(ticks < 100);
    }
    let stale_ticks = 9 + ticks;
    assert!((50..=52).contains(&stale_ticks), "{stale_ticks}");
    assert!(events
        .iter()
        .any(|e| matches!(e, Event::Error { text, .. } if text.contains("watchdog"))));
}

#[test]
fn movel_with_a_blend_radius_rounds_the_corner_without_stopping() {
    let mut c = controller();
    let start = c.snapshot().actual_tcp_pose;
    let mut corner = start;
    corner[0] += 0.05;
    let mut goal = corner;
    goal[2] -= 0.04;
    c.submit_script(&format!(
        "def b():\n  movel({}, a=1.0, v=0.1, r=0.01)\n  movel({}, a=1.0, v=0.1)\nend\n",
        pose_literal(&corner),
        pose_literal(&goal)
    ));
    let mut events = Vec::new();
    let mut nearest_corner = f64::INFINITY;
    let mut slowest_mid = f64::INFINITY;
    let mut ticks = 0;
    while ticks < 20_000 {
        c.step();
        c.drain_events(&mut events);
        ticks += 1;
        let s = c.snapshot();
        let p = s.actual_tcp_pose;
        let d =
            ((p[0] - corner[0]).powi(2) + (p[1] - corner[1]).powi(2) + (p[2] - corner[2]).powi(2))
                .sqrt();
        nearest_corner = nearest_corner.min(d);
        let speed = s.actual_tcp_speed[..3]
            .iter()
            .map(|v| v * v)
            .sum::<f64>()
            .sqrt();
        if d < 0.005 {
            slowest_mid = slowest_mid.min(speed);
        }
        if stopped(&c) && s.actual_qd == [0.0; 6] {
            break;
        }
    }
    assert!(
        !events
            .iter()
            .any(|e| matches!(e, Event::RuntimeException { .. })),
        "{events:?}"
    );
    // It passes the corner inside the radius, without touching it and without stopping.
    assert!(
        nearest_corner > 1e-4 && nearest_corner < 0.01,
        "{nearest_corner}"
    );
    assert!(
        slowest_mid > 0.02,
        "slowed to {slowest_mid} m/s at the corner"
    );
    let s = c.snapshot();
    assert!(c.resolution().is_on_grid(&s.actual_q, 1e-12));
    let p = s.actual_tcp_pose;
    let end =
        ((p[0] - goal[0]).powi(2) + (p[1] - goal[1]).powi(2) + (p[2] - goal[2]).powi(2)).sqrt();
    assert!(end < 2e-4, "{end} m from the goal");
}
