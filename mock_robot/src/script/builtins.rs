//! The built-in functions: their parameters, which of them suspend the calling thread, and
//! what they do. Pose arithmetic is computed here; motion, kinematics and registers go to
//! the [`ScriptHost`].
//!
//! Names a controller knows but the mock does not simulate (force mode, freedrive, tool
//! contact, …) compile, so that a program such as ur_rtde's control script loads, and fail
//! with a RUNTIME_EXCEPTION at their line and column when a program calls them.

use super::interp::{Value, Wait};
use super::{Pos, RegisterKind, ScriptError, ScriptErrorKind, ScriptHost};
use crate::sim::{pose_isometry, pose_vector};

/// A built-in: its parameters (name, default) and whether it suspends the program.
pub(crate) struct Builtin {
    pub name: &'static str,
    pub params: &'static [(&'static str, Option<f64>)],
    pub blocking: bool,
    /// Known to URScript, not simulated: a call fails with a RUNTIME_EXCEPTION.
    pub unsupported: bool,
}

const fn b(
    name: &'static str,
    params: &'static [(&'static str, Option<f64>)],
    blocking: bool,
) -> Builtin {
    Builtin {
        name,
        params,
        blocking,
        unsupported: false,
    }
}

/// Marks an absent optional argument that has no numeric default.
const ABSENT: Option<f64> = Some(f64::NAN);

const BUILTINS: &[Builtin] = &[
    b(
        "movej",
        &[
            ("q", None),
            ("a", Some(1.4)),
            ("v", Some(1.05)),
            ("t", Some(0.0)),
            ("r", Some(0.0)),
        ],
        true,
    ),
    b(
        "movel",
        &[
            ("pose", None),
            ("a", Some(1.2)),
            ("v", Some(0.25)),
            ("t", Some(0.0)),
            ("r", Some(0.0)),
        ],
        true,
    ),
    b(
        "speedj",
        &[("qd", None), ("a", None), ("t", Some(0.0))],
        true,
    ),
    b(
        "servoj",
        &[
            ("q", None),
            ("a", Some(0.0)),
            ("v", Some(0.0)),
            ("t", Some(0.002)),
            ("lookahead_time", Some(0.1)),
            ("gain", Some(300.0)),
        ],
        true,
    ),
    b("stopj", &[("a", None)], true),
    b("stopl", &[("a", None), ("aRot", ABSENT)], true),
    b("sleep", &[("t", None)], true),
    b("sync", &[], true),
    b("protective_stop", &[], true),
    b("textmsg", &[("s1", None), ("s2", ABSENT)], false),
    b("set_tcp", &[("pose", None)], false),
    b("set_payload", &[("m", None), ("cog", ABSENT)], false),
    b("set_payload_mass", &[("m", None)], false),
    b(
        "set_target_payload",
        &[("m", None), ("cog", None), ("inertia", ABSENT)],
        false,
    ),
    b("force_mode_set_gain_scaling", &[("scaling", None)], false),
    b("force_mode_set_damping", &[("damping", None)], false),
    b(
        "rtde_set_watchdog",
        &[
            ("variable_name", None),
            ("min_frequency", None),
            ("action", ABSENT),
        ],
        false,
    ),
    b("get_actual_joint_positions", &[], false),
    b("get_target_joint_positions", &[], false),
    b("get_actual_tcp_pose", &[], false),
    b("get_target_tcp_pose", &[], false),
    b("get_tcp_offset", &[], false),
    b("get_actual_tool_flange_pose", &[], false),
    b("get_steptime", &[], false),
    b("get_target_payload", &[], false),
    b("get_target_payload_cog", &[], false),
    b("is_steady", &[], false),
    b(
        "get_inverse_kin",
        &[
            ("x", None),
            ("qnear", ABSENT),
            ("maxPositionError", Some(1e-10)),
            ("maxOrientationError", Some(1e-10)),
            ("tcp", ABSENT),
        ],
        false,
    ),
    b(
        "get_inverse_kin_has_solution",
        &[
            ("pose", None),
            ("qnear", ABSENT),
            ("maxPositionError", Some(1e-10)),
            ("maxOrientationError", Some(1e-10)),
            ("tcp", ABSENT),
        ],
        false,
    ),
    b("get_forward_kin", &[("q", ABSENT), ("tcp", ABSENT)], false),
    b(
        "pose_trans",
        &[("p_from", None), ("p_from_to", None)],
        false,
    ),
    b("pose_inv", &[("p_from", None)], false),
    b("pose_add", &[("p_1", None), ("p_2", None)], false),
    b("pose_sub", &[("p_to", None), ("p_from", None)], false),
    b("pose_dist", &[("p_from", None), ("p_to", None)], false),
    b("read_input_boolean_register", &[("address", None)], false),
    b("read_input_integer_register", &[("address", None)], false),
    b("read_input_float_register", &[("address", None)], false),
    b("read_output_boolean_register", &[("address", None)], false),
    b("read_output_integer_register", &[("address", None)], false),
    b("read_output_float_register", &[("address", None)], false),
    b(
        "write_output_boolean_register",
        &[("address", None), ("value", None)],
        false,
    ),
    b(
        "write_output_integer_register",
        &[("address", None), ("value", None)],
        false,
    ),
    b(
        "write_output_float_register",
        &[("address", None), ("value", None)],
        false,
    ),
    b("d2r", &[("d", None)], false),
    b("r2d", &[("r", None)], false),
    b("sqrt", &[("f", None)], false),
    b("sin", &[("f", None)], false),
    b("cos", &[("f", None)], false),
    b("tan", &[("f", None)], false),
    b("fabs", &[("f", None)], false),
    b("floor", &[("f", None)], false),
    b("ceil", &[("f", None)], false),
    b("norm", &[("a", None)], false),
    b("to_str", &[("val", None)], false),
];

/// URScript functions the mock knows by name but does not simulate.
const UNSUPPORTED: &[&str] = &[
    "speedl",
    "servoc",
    "servol",
    "movep",
    "movec",
    "force_mode",
    "end_force_mode",
    "zero_ftsensor",
    "teach_mode",
    "end_teach_mode",
    "freedrive_mode",
    "end_freedrive_mode",
    "get_freedrive_status",
    "tool_contact",
    "get_target_tcp_speed",
    "get_actual_tcp_speed",
    "get_actual_joint_positions_history",
    "get_joint_torques",
    "get_target_waypoint",
    "enable_external_ft_sensor",
    "ft_rtde_input_enable",
    "set_gravity",
    "get_target_payload_inertia",
    "is_within_safety_limits",
    "direct_torque",
    "get_mass_matrix",
    "get_jacobian",
];

/// The built-in called `name`, supported or not.
pub(crate) fn find(name: &str) -> Option<&'static Builtin> {
    if let Some(def) = BUILTINS.iter().find(|b| b.name == name) {
        return Some(def);
    }
    static UNSUPPORTED_DEFS: std::sync::OnceLock<Vec<Builtin>> = std::sync::OnceLock::new();
    UNSUPPORTED_DEFS
        .get_or_init(|| {
            UNSUPPORTED
                .iter()
                .map(|n| Builtin {
                    name: n,
                    params: &[],
                    blocking: false,
                    unsupported: true,
                })
                .collect()
        })
        .iter()
        .find(|b| b.name == name)
}

/// The RUNTIME_EXCEPTION of a call to a function the mock does not simulate.
pub(crate) fn unsupported(name: &str, pos: Pos) -> ScriptError {
    ScriptError::runtime(
        pos,
        format!("{name} is not supported by the mock controller"),
    )
}

fn is_absent(v: &Value) -> bool {
    matches!(v, Value::Float(f) if f.is_nan())
}

fn pose_of(v: &Value, pos: Pos) -> Result<[f64; 6], ScriptError> {
    match v {
        Value::Pose(p) if p.iter().all(|x| x.is_finite()) => Ok(*p),
        Value::Pose(_) => Err(ScriptError::runtime(pos, "pose is not finite".into())),
        other => Err(ScriptError::type_error(
            pos,
            format!("expected a pose, got {}", other.type_name()),
        )),
    }
}

fn compose(a: &[f64; 6], b: &[f64; 6]) -> [f64; 6] {
    pose_vector(&(pose_isometry(a) * pose_isometry(b)))
}

/// Runs built-in `def` with its bound arguments.
pub(crate) fn call(
    def: &Builtin,
    values: &[(Value, Pos)],
    pos: Pos,
    host: &mut dyn ScriptHost,
) -> Result<(Value, Option<Wait>), ScriptError> {
    let name = def.name;
    if def.unsupported {
        return Err(unsupported(name, pos));
    }
    let num = |i: usize| -> Result<f64, ScriptError> { number(&values[i].0, values[i].1) };
    let pose = |i: usize| pose_of(&values[i].0, values[i].1);
    let host_err = |m: String| ScriptError::runtime(pos, format!("{name}: {m}"));
    let value = |v: Value| Ok((v, None));
    let none = Ok((Value::None, None));
    match name {
        "movej" => {
            let q = match &values[0].0 {
                Value::Pose(p) => host.inverse_kin(*p, None).map_err(host_err)?,
                other => joints(other, values[0].1)?,
            };
            let (a, v, t, r) = (num(1)?, num(2)?, num(3)?, num(4)?);
            host.movej(q, a, v, t, r).map_err(host_err)?;
            let wait = if r > 0.0 { Wait::Blend } else { Wait::Motion };
            Ok((Value::None, Some(wait)))
        }
        "movel" => {
            let target = match &values[0].0 {
                Value::List(_) => {
                    let q = joints(&values[0].0, values[0].1)?;
                    host.forward_kin(q, None).map_err(host_err)?
                }
                _ => pose(0)?,
            };
            let (a, v, t, r) = (num(1)?, num(2)?, num(3)?, num(4)?);
            host.movel(target, a, v, t, r).map_err(host_err)?;
            let wait = if r > 0.0 { Wait::Blend } else { Wait::Motion };
            Ok((Value::None, Some(wait)))
        }
        "speedj" => {
            let qd = joints(&values[0].0, values[0].1)?;
            let (a, t) = (num(1)?, num(2)?);
            if !t.is_finite() || t < 0.0 {
                return Err(host_err(format!("bad time t={t}")));
            }
            host.speedj(qd, a).map_err(host_err)?;
            // Without t it returns at once (the next tick), so a loop re-reads its target.
            let wait = if t > 0.0 {
                Wait::Until(host.now() + t)
            } else {
                Wait::AfterTick(host.tick())
            };
            Ok((Value::None, Some(wait)))
        }
        "servoj" => {
            let q = joints(&values[0].0, values[0].1)?;
            let (t, lookahead, gain) = (num(3)?, num(4)?, num(5)?);
            if !t.is_finite() || t <= 0.0 {
                return Err(host_err(format!("bad time t={t}")));
            }
            if !(0.03..=0.2).contains(&lookahead) {
                return Err(host_err(format!(
                    "lookahead_time {lookahead} outside 0.03..0.2 s"
                )));
            }
            if !(100.0..=2000.0).contains(&gain) {
                return Err(host_err(format!("gain {gain} outside 100..2000")));
            }
            host.servoj(q, lookahead, gain).map_err(host_err)?;
            Ok((Value::None, Some(Wait::Until(host.now() + t))))
        }
        "stopj" => {
            host.stopj(num(0)?).map_err(host_err)?;
            Ok((Value::None, Some(Wait::Motion)))
        }
        "stopl" => {
            host.stopl(num(0)?).map_err(host_err)?;
            Ok((Value::None, Some(Wait::Motion)))
        }
        "sleep" => {
            let t = num(0)?;
            if !t.is_finite() || t < 0.0 {
                return Err(host_err(format!("bad time {t}")));
            }
            Ok((Value::None, Some(Wait::Until(host.now() + t))))
        }
        "sync" => Ok((Value::None, Some(Wait::AfterTick(host.tick())))),
        "protective_stop" => {
            host.protective_stop().map_err(host_err)?;
            Ok((Value::None, Some(Wait::AfterTick(host.tick()))))
        }
        "textmsg" => {
            let mut text = values[0].0.to_string();
            if !is_absent(&values[1].0) {
                text.push_str(&values[1].0.to_string());
            }
            host.textmsg(text);
            none
        }
        "set_tcp" => match &values[0].0 {
            Value::Pose(p) if p.iter().all(|v| v.is_finite()) => {
                host.set_tcp(*p);
                none
            }
            other => Err(ScriptError::type_error(
                values[0].1,
                format!("set_tcp needs a finite pose, not {}", other.type_name()),
            )),
        },
        "set_payload" | "set_payload_mass" | "set_target_payload" => {
            let m = num(0)?;
            let cog = match values.get(1).map(|v| &v.0) {
                None => None,
                Some(v) if is_absent(v) => None,
                Some(v) => {
                    let c = list_of(v, 3, values[1].1)?;
                    Some([c[0], c[1], c[2]])
                }
            };
            host.set_payload(m, cog).map_err(host_err)?;
            none
        }
        "force_mode_set_gain_scaling" => {
            // Parameters of force_mode, which the mock refuses: checked, with no effect.
            let s = num(0)?;
            if !(0.0..=2.0).contains(&s) {
                return Err(host_err(format!("scaling {s} outside 0..2")));
            }
            none
        }
        "force_mode_set_damping" => {
            let d = num(0)?;
            if !(0.0..=1.0).contains(&d) {
                return Err(host_err(format!("damping {d} outside 0..1")));
            }
            none
        }
        "rtde_set_watchdog" => {
            let Value::Str(var) = &values[0].0 else {
                return Err(ScriptError::type_error(
                    values[0].1,
                    "variable_name must be a string".into(),
                ));
            };
            let action = match &values[2].0 {
                v if is_absent(v) => "pause".to_string(),
                Value::Str(s) => s.clone(),
                other => {
                    return Err(ScriptError::type_error(
                        values[2].1,
                        format!("action must be a string, not {}", other.type_name()),
                    ))
                }
            };
            host.set_watchdog(var, num(1)?, &action).map_err(host_err)?;
            none
        }
        "get_actual_joint_positions" => value(joint_list(host.actual_q())),
        "get_target_joint_positions" => value(joint_list(host.target_q())),
        "get_actual_tcp_pose" => value(Value::Pose(host.actual_tcp_pose())),
        "get_target_tcp_pose" => value(Value::Pose(host.target_tcp_pose())),
        "get_tcp_offset" => value(Value::Pose(host.tcp_offset())),
        "get_actual_tool_flange_pose" => value(Value::Pose(
            host.forward_kin(host.actual_q(), Some([0.0; 6]))
                .map_err(host_err)?,
        )),
        "get_steptime" => value(Value::Float(host.period_s())),
        "get_target_payload" => value(Value::Float(host.payload().0)),
        "get_target_payload_cog" => value(Value::List(
            host.payload().1.iter().map(|v| Value::Float(*v)).collect(),
        )),
        "is_steady" => value(Value::Bool(!host.is_moving())),
        "get_inverse_kin" | "get_inverse_kin_has_solution" => {
            let x = pose(0)?;
            let qnear = if is_absent(&values[1].0) {
                None
            } else {
                Some(joints(&values[1].0, values[1].1)?)
            };
            if !is_absent(&values[4].0) {
                return Err(host_err(
                    "the tcp argument is not supported by the mock".into(),
                ));
            }
            let q = host.inverse_kin(x, qnear);
            if name == "get_inverse_kin" {
                value(joint_list(q.map_err(host_err)?))
            } else {
                value(Value::Bool(q.is_ok()))
            }
        }
        "get_forward_kin" => {
            let q = if is_absent(&values[0].0) {
                host.actual_q()
            } else {
                joints(&values[0].0, values[0].1)?
            };
            let tcp = if is_absent(&values[1].0) {
                None
            } else {
                Some(pose(1)?)
            };
            value(Value::Pose(host.forward_kin(q, tcp).map_err(host_err)?))
        }
        "pose_trans" => value(Value::Pose(compose(&pose(0)?, &pose(1)?))),
        "pose_inv" => value(Value::Pose(pose_vector(
            &pose_isometry(&pose(0)?).inverse(),
        ))),
        "pose_add" => {
            // Translations add; rotations compose (R1 · R2), as URScript defines it.
            let (a, b) = (pose(0)?, pose(1)?);
            let r = pose_isometry(&[0.0, 0.0, 0.0, a[3], a[4], a[5]]).rotation
                * pose_isometry(&[0.0, 0.0, 0.0, b[3], b[4], b[5]]).rotation;
            let r = r.scaled_axis();
            value(Value::Pose([
                a[0] + b[0],
                a[1] + b[1],
                a[2] + b[2],
                r.x,
                r.y,
                r.z,
            ]))
        }
        "pose_sub" => {
            // Translations subtract; rotation R2⁻¹ · R1.
            let (a, b) = (pose(0)?, pose(1)?);
            let r = pose_isometry(&[0.0, 0.0, 0.0, b[3], b[4], b[5]])
                .rotation
                .inverse()
                * pose_isometry(&[0.0, 0.0, 0.0, a[3], a[4], a[5]]).rotation;
            let r = r.scaled_axis();
            value(Value::Pose([
                a[0] - b[0],
                a[1] - b[1],
                a[2] - b[2],
                r.x,
                r.y,
                r.z,
            ]))
        }
        "pose_dist" => {
            let (a, b) = (pose(0)?, pose(1)?);
            let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
            value(Value::Float(d))
        }
        n if n.starts_with("read_") => {
            let output = n.starts_with("read_output");
            let kind = register_kind(n);
            let index = integer(&values[0].0, values[0].1)?;
            let v = host.read_register(kind, output, index).map_err(host_err)?;
            Ok((v, None))
        }
        n if n.starts_with("write_output") => {
            let kind = register_kind(n);
            let index = integer(&values[0].0, values[0].1)?;
            host.write_register(kind, index, &values[1].0)
                .map_err(|m| ScriptError::type_error(values[1].1, format!("{name}: {m}")))?;
            none
        }
        "d2r" => value(Value::Float(num(0)?.to_radians())),
        "r2d" => value(Value::Float(num(0)?.to_degrees())),
        "sqrt" => {
            let x = num(0)?;
            if x < 0.0 {
                return Err(host_err(format!("negative argument {x}")));
            }
            value(Value::Float(x.sqrt()))
        }
        "sin" => value(Value::Float(num(0)?.sin())),
        "cos" => value(Value::Float(num(0)?.cos())),
        "tan" => value(Value::Float(num(0)?.tan())),
        "fabs" => value(Value::Float(num(0)?.abs())),
        "floor" => value(Value::Int(num(0)?.floor() as i64)),
        "ceil" => value(Value::Int(num(0)?.ceil() as i64)),
        "norm" => {
            let n = match &values[0].0 {
                Value::List(items) => {
                    let mut s = 0.0;
                    for item in items {
                        let x = number(item, values[0].1)?;
                        s += x * x;
                    }
                    s.sqrt()
                }
                Value::Pose(p) => p.iter().map(|x| x * x).sum::<f64>().sqrt(),
                other => number(other, values[0].1)?.abs(),
            };
            value(Value::Float(n))
        }
        "to_str" => value(Value::Str(values[0].0.to_string())),
        _ => Err(ScriptError {
            kind: ScriptErrorKind::NameNotFound,
            pos,
            message: name.to_string(),
        }),
    }
}

fn register_kind(name: &str) -> RegisterKind {
    if name.contains("boolean") {
        RegisterKind::Bool
    } else if name.contains("integer") {
        RegisterKind::Int
    } else {
        RegisterKind::Float
    }
}

pub(crate) fn number(v: &Value, pos: Pos) -> Result<f64, ScriptError> {
    v.as_f64().ok_or_else(|| {
        ScriptError::type_error(pos, format!("expected a number, got {}", v.type_name()))
    })
}

pub(crate) fn integer(v: &Value, pos: Pos) -> Result<i64, ScriptError> {
    match v {
        Value::Int(i) => Ok(*i),
        other => Err(ScriptError::type_error(
            pos,
            format!("expected an int, got {}", other.type_name()),
        )),
    }
}

fn list_of(v: &Value, n: usize, pos: Pos) -> Result<Vec<f64>, ScriptError> {
    match v {
        Value::List(items) if items.len() == n => {
            items.iter().map(|item| number(item, pos)).collect()
        }
        other => Err(ScriptError::type_error(
            pos,
            format!("expected a list of {n} numbers, got {}", other.type_name()),
        )),
    }
}

fn joints(v: &Value, pos: Pos) -> Result<hp_arm::Joints, ScriptError> {
    match v {
        Value::List(items) if items.len() == 6 => {
            let mut q = [0.0; 6];
            for (slot, item) in q.iter_mut().zip(items) {
                *slot = number(item, pos)?;
                if !slot.is_finite() {
                    return Err(ScriptError::runtime(
                        pos,
                        "joint value is not finite".into(),
                    ));
                }
            }
            Ok(q)
        }
        Value::List(items) => Err(ScriptError::type_error(
            pos,
            format!("expected 6 joint values, got {}", items.len()),
        )),
        other => Err(ScriptError::type_error(
            pos,
            format!(
                "expected a list of 6 joint values, got {}",
                other.type_name()
            ),
        )),
    }
}

fn joint_list(q: hp_arm::Joints) -> Value {
    Value::List(q.iter().map(|v| Value::Float(*v)).collect())
}
