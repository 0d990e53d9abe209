//! The RTDE server (30004), on the rtde crate's codec.
//!
//! Semantics (reference rtde.md §2.5): v2 and v1; exactly one reply per request, in order;
//! empty names ignored; `NOT_FOUND` for unknown, input-only or version-gated names; `IN_USE`
//! only across connections; input recipe ids from 1 per connection, in setup order; `S`
//! refused without an output recipe; S → P → I → S; data packages at the requested
//! frequency, capped at 125 Hz (CB3) or 500 Hz (e-Series); inputs accepted before `S`.

use std::sync::Arc;
use std::time::{Duration, Instant};

use hp_arm::RobotModel;
use hp_rtde::rtde::{
    self, ClientPackage, ControllerPackage, FieldStatus, PauseReply, ProtocolVersion, Recipe,
    RecipeField, RequestProtocolVersionReply, RtdeType, SetupInputsReply, SetupOutputsReply,
    StartReply, Value,
};
use hp_rtde::Error as CodecError;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::tcp::OwnedWriteHalf;
use tokio::net::TcpStream;

use crate::server::{Shared, Shutdown};
use crate::sim::modes::{runtime_state, safety_status_bits};
use crate::sim::{Controller, Snapshot, REGISTER_COUNT};

/// A client that does not take a package within this time is dropped, as a controller does.
const WRITE_TIMEOUT: Duration = Duration::from_secs(2);

/// Where an output field's value comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Out {
    Timestamp,
    TargetQ,
    TargetQd,
    TargetQdd,
    ActualQ,
    ActualQd,
    ActualTcpPose,
    ActualTcpSpeed,
    TargetTcpPose,
    TargetTcpSpeed,
    TcpOffset,
    ElbowPosition,
    RobotMode,
    SafetyMode,
    SafetyStatus,
    RuntimeState,
    RobotStatusBits,
    SafetyStatusBits,
    JointMode,
    ScriptControlLine,
    SpeedScaling,
    TargetSpeedFraction,
    ControlStep,
    InputBits(u32),
    OutputBits(u32),
    InputBit(u32),
    OutputBit(u32),
    InputInt(usize),
    OutputInt(usize),
    InputDouble(usize),
    OutputDouble(usize),
    DigitalOutputBits,
    ConfigurableDigitalOutputBits,
    StandardAnalogOutput(usize),
    Const(Value),
}

/// Where an input field's value goes.
#[derive(Debug, Clone, Copy, PartialEq)]
enum In {
    InputBits(u32),
    InputBit(u32),
    InputInt(usize),
    InputDouble(usize),
    SpeedSliderMask,
    SpeedSliderFraction,
    StandardDigitalOutputMask,
    StandardDigitalOutput,
    ConfigurableDigitalOutputMask,
    ConfigurableDigitalOutput,
    ToolDigitalOutputMask,
    ToolDigitalOutput,
    StandardAnalogOutput(usize),
    Ignored,
}

fn register(name: &str, prefix: &str, count: usize) -> Option<usize> {
    let n: usize = name.strip_prefix(prefix)?.parse().ok()?;
    (n < count).then_some(n)
}

/// The input fields a client may write.
fn input_source(name: &str) -> Option<In> {
    Some(match name {
        "input_bit_registers0_to_31" => In::InputBits(0),
        "input_bit_registers32_to_63" => In::InputBits(32),
        "speed_slider_mask" => In::SpeedSliderMask,
        "speed_slider_fraction" => In::SpeedSliderFraction,
        "standard_digital_output_mask" => In::StandardDigitalOutputMask,
        "standard_digital_output" => In::StandardDigitalOutput,
        "configurable_digital_output_mask" => In::ConfigurableDigitalOutputMask,
        "configurable_digital_output" => In::ConfigurableDigitalOutput,
        "tool_digital_output_mask" => In::ToolDigitalOutputMask,
        "tool_digital_output" => In::ToolDigitalOutput,
        "standard_analog_output_0" => In::StandardAnalogOutput(0),
        "standard_analog_output_1" => In::StandardAnalogOutput(1),
        "standard_analog_output_mask" | "standard_analog_output_type" | "external_force_torque" => {
            In::Ignored
        }
        _ => {
            if let Some(n) = register(name, "input_int_register_", REGISTER_COUNT) {
                In::InputInt(n)
            } else if let Some(n) = register(name, "input_double_register_", REGISTER_COUNT) {
                In::InputDouble(n)
            } else if let Some(n) = register(name, "input_bit_register_", 128).filter(|n| *n >= 64)
            {
                In::InputBit(n as u32)
            } else {
                return None;
            }
        }
    })
}

/// The output fields this controller streams; `None` for input-only, unknown and
/// version-gated names (NOT_FOUND).
fn output_source(name: &str, ty: RtdeType, model: RobotModel) -> Option<Out> {
    let cb3 = model == RobotModel::Ur3;
    Some(match name {
        "timestamp" => Out::Timestamp,
        "target_q" => Out::TargetQ,
        "target_qd" => Out::TargetQd,
        "target_qdd" => Out::TargetQdd,
        "actual_q" => Out::ActualQ,
        "actual_qd" => Out::ActualQd,
        "actual_TCP_pose" => Out::ActualTcpPose,
        "actual_TCP_speed" => Out::ActualTcpSpeed,
        "target_TCP_pose" => Out::TargetTcpPose,
        "target_TCP_speed" => Out::TargetTcpSpeed,
        "tcp_offset" => Out::TcpOffset,
        "elbow_position" => Out::ElbowPosition,
        "robot_mode" => Out::RobotMode,
        "safety_mode" => Out::SafetyMode,
        "safety_status" => Out::SafetyStatus,
        "runtime_state" => Out::RuntimeState,
        "robot_status_bits" => Out::RobotStatusBits,
        "safety_status_bits" => Out::SafetyStatusBits,
        "joint_mode" => Out::JointMode,
        "script_control_line" => Out::ScriptControlLine,
        "speed_scaling" => Out::SpeedScaling,
        "target_speed_fraction" => Out::TargetSpeedFraction,
        "control_step" => Out::ControlStep,
        "input_bit_registers0_to_31" => Out::InputBits(0),
        "input_bit_registers32_to_63" => Out::InputBits(32),
        "output_bit_registers0_to_31" => Out::OutputBits(0),
        "output_bit_registers32_to_63" => Out::OutputBits(32),
        "actual_digital_output_bits" => Out::DigitalOutputBits,
        "actual_configurable_digital_output_bits" => Out::ConfigurableDigitalOutputBits,
        "standard_analog_output0" => Out::StandardAnalogOutput(0),
        "standard_analog_output1" => Out::StandardAnalogOutput(1),
        // Version-gated names (reference rtde.md §3): 5.9+, 5.23+.
        "ft_raw_wrench" if cb3 => return None,
        "actual_current_as_torque" => return None,
        // Input-only names.
        "speed_slider_mask"
        | "speed_slider_fraction"
        | "standard_digital_output_mask"
        | "standard_digital_output"
        | "configurable_digital_output_mask"
        | "configurable_digital_output"
        | "tool_digital_output_mask"
        | "tool_digital_output"
        | "standard_analog_output_0"
        | "standard_analog_output_1"
        | "standard_analog_output_mask"
        | "standard_analog_output_type"
        | "external_force_torque" => return None,
        // Plausible constants for what the mock does not simulate (voltages, temperatures).
        "actual_main_voltage" | "actual_robot_voltage" => Out::Const(Value::Double(48.0)),
        "actual_robot_current" => Out::Const(Value::Double(0.6)),
        "joint_temperatures" => Out::Const(Value::Vector6d([31.0; 6])),
        "actual_joint_voltage" => Out::Const(Value::Vector6d([47.6; 6])),
        "tool_temperature" => Out::Const(Value::Double(30.0)),
        "actual_execution_time" => Out::Const(Value::Double(0.25)),
        "target_execution_time" => Out::Const(Value::Double(2.0)),
        "target_gravity" => Out::Const(Value::Vector3d([0.0, 0.0, -9.82])),
        "payload" => Out::Const(Value::Double(0.05)),
        "tool_output_voltage" => Out::Const(Value::Int32(24)),
        _ => {
            if let Some(n) = register(name, "input_int_register_", REGISTER_COUNT) {
                Out::InputInt(n)
            } else if let Some(n) = register(name, "output_int_register_", REGISTER_COUNT) {
                Out::OutputInt(n)
            } else if let Some(n) = register(name, "input_double_register_", REGISTER_COUNT) {
                Out::InputDouble(n)
            } else if let Some(n) = register(name, "output_double_register_", REGISTER_COUNT) {
                Out::OutputDouble(n)
            } else if let Some(n) = register(name, "input_bit_register_", 128) {
                Out::InputBit(n as u32)
            } else if let Some(n) = register(name, "output_bit_register_", 128) {
                Out::OutputBit(n as u32)
            } else {
                // Every other standard field: its type's zero (currents, forces, IO).
                Out::Const(ty.zero())
            }
        }
    })
}

impl Out {
    fn value(self, s: &Snapshot) -> Value {
        let r = &s.registers;
        match self {
            Out::Timestamp => Value::Double(s.timestamp),
            Out::TargetQ => Value::Vector6d(s.target_q),
            Out::TargetQd => Value::Vector6d(s.target_qd),
            Out::TargetQdd => Value::Vector6d(s.target_qdd),
            Out::ActualQ => Value::Vector6d(s.actual_q),
            Out::ActualQd => Value::Vector6d(s.actual_qd),
            Out::ActualTcpPose => Value::Vector6d(s.actual_tcp_pose),
            Out::ActualTcpSpeed | Out::TargetTcpSpeed => Value::Vector6d(s.actual_tcp_speed),
            Out::TargetTcpPose => Value::Vector6d(s.target_tcp_pose),
            Out::TcpOffset => Value::Vector6d(s.tcp_offset),
            Out::ElbowPosition => Value::Vector3d(s.elbow_position),
            Out::RobotMode => Value::Int32(s.robot_mode.value()),
            Out::SafetyMode | Out::SafetyStatus => Value::Int32(s.safety_mode.value()),
            Out::RuntimeState => Value::Uint32(runtime_state(s.program_state)),
            Out::RobotStatusBits => Value::Uint32(s.robot_status_bits()),
            Out::SafetyStatusBits => Value::Uint32(safety_status_bits(s.safety_mode)),
            Out::JointMode => Value::Vector6Int32(s.joint_mode()),
            Out::ScriptControlLine => Value::Uint32(s.script_line),
            Out::SpeedScaling => Value::Double(1.0),
            Out::TargetSpeedFraction => Value::Double(s.io.speed_slider_fraction),
            Out::ControlStep => Value::Uint64(s.tick),
            Out::InputBits(base) => Value::Uint32((r.input_bits >> base) as u32),
            Out::OutputBits(base) => Value::Uint32((r.output_bits >> base) as u32),
            Out::InputBit(n) => Value::Bool(r.input_bits >> n & 1 == 1),
            Out::OutputBit(n) => Value::Bool(r.output_bits >> n & 1 == 1),
            Out::InputInt(n) => Value::Int32(r.input_int[n]),
            Out::OutputInt(n) => Value::Int32(r.output_int[n]),
            Out::InputDouble(n) => Value::Double(r.input_double[n]),
            Out::OutputDouble(n) => Value::Double(r.output_double[n]),
            Out::DigitalOutputBits => Value::Uint64(u64::from(s.io.standard_digital_output)),
            Out::ConfigurableDigitalOutputBits => {
                Value::Uint64(u64::from(s.io.configurable_digital_output))
            }
            Out::StandardAnalogOutput(i) => Value::Double(s.io.standard_analog_output[i]),
            Out::Const(v) => v,
        }
    }
}

/// The output recipe of a connection, with its value sources and a reusable value buffer.
struct Outputs {
    recipe: Recipe,
    sources: Vec<Out>,
    values: Vec<Value>,
    frequency: f64,
}

struct Inputs {
    recipe: Recipe,
    sinks: Vec<In>,
    values: Vec<Value>,
}

/// One RTDE connection's protocol state.
struct Session {
    id: u64,
    version: ProtocolVersion,
    outputs: Option<Outputs>,
    output_recipe_id: u8,
    inputs: Vec<Inputs>,
    streaming: bool,
    /// Sending phase: accumulates frequency × ticks; a package goes out per controller rate.
    phase: f64,
    last_tick: u64,
    max_frequency: f64,
    rate: f64,
}

/// Serves one RTDE connection until it closes, misbehaves, is dropped by fault injection,
/// or the mock shuts down.
pub(crate) async fn serve(stream: TcpStream, shared: Arc<Shared>, mut shutdown: Shutdown) {
    let id = shared
        .next_connection
        .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let (mut rd, mut wr) = stream.into_split();
    let rate = crate::sim::controller_rate_hz(shared.model);
    let mut session = Session {
        id,
        version: ProtocolVersion::V1,
        outputs: None,
        output_recipe_id: 0,
        inputs: Vec::new(),
        streaming: false,
        phase: 0.0,
        last_tick: 0,
        max_frequency: shared.version().max_frequency(),
        rate,
    };
    let mut ticks: Option<tokio::sync::broadcast::Receiver<Snapshot>> = None;
    let mut drop_rx = shared.rtde_faults.drop.subscribe();
    let mut buf: Vec<u8> = Vec::with_capacity(8192);
    let mut chunk = vec![0u8; 8192];
    let mut out: Vec<u8> = Vec::with_capacity(4096);
    loop {
        tokio::select! {
            _ = shutdown.requested() => break,
            _ = drop_rx.changed() => {
                tracing::info!(connection = id, "RTDE connection dropped by fault injection");
                break;
            }
            n = rd.read(&mut chunk) => {
                let n = match n {
                    Ok(0) | Err(_) => break,
                    Ok(n) => n,
                };
                buf.extend_from_slice(&chunk[..n]);
                out.clear();
                match handle_packages(&mut buf, &mut session, &shared, &mut out) {
                    Ok(()) => {}
                    Err(e) => {
                        tracing::warn!(connection = id, error = %e, "closing RTDE connection");
                        let _ = send(&mut wr, &out).await;
                        break;
                    }
                }
                if !out.is_empty() && send(&mut wr, &out).await.is_err() {
                    break;
                }
                // Streaming follows S and P: subscribe to the ticks only while streaming, so
                // no backlog builds up before S.
                match (session.streaming, ticks.is_some()) {
                    (true, false) => ticks = Some(shared.ticks.subscribe()),
                    (false, true) => ticks = None,
                    _ => {}
                }
            }
            tick = next_tick(&mut ticks) => {
                let snapshot = match tick {
                    Ok(s) => s,
                    Err(tokio::sync::broadcast::error::RecvError::Lagged(n)) => {
                        tracing::debug!(connection = id, n, "RTDE stream fell behind; skipped");
                        continue;
                    }
                    Err(tokio::sync::broadcast::error::RecvError::Closed) => break,
                };
                out.clear();
                if session.due(&snapshot, &shared) {
                    if let Some(o) = session.outputs.as_mut() {
                        for (v, src) in o.values.iter_mut().zip(&o.sources) {
                            *v = src.value(&snapshot);
                        }
                        let id = (session.version >= ProtocolVersion::V2)
                            .then_some(session.output_recipe_id);
                        if let Err(e) = rtde::encode_data(id, &o.recipe, &o.values, &mut out) {
                            tracing::error!(error = %e, "encoding a data package");
                            break;
                        }
                    }
                    if send(&mut wr, &out).await.is_err() {
                        tracing::info!(connection = id, "RTDE client stopped reading; dropped");
                        break;
                    }
                }
            }
        }
    }
    release_inputs(&shared, id);
}

async fn next_tick(
    ticks: &mut Option<tokio::sync::broadcast::Receiver<Snapshot>>,
) -> Result<Snapshot, tokio::sync::broadcast::error::RecvError> {
    match ticks {
        Some(rx) => rx.recv().await,
        None => std::future::pending().await,
    }
}

impl Session {
    /// Whether this tick's package is due at the session's frequency (and not stalled).
    fn due(&mut self, s: &Snapshot, shared: &Shared) -> bool {
        let ticks = s.tick.saturating_sub(self.last_tick).max(1);
        self.last_tick = s.tick;
        let Some(o) = self.outputs.as_ref() else {
            return false;
        };
        self.phase += o.frequency * ticks as f64;
        if self.phase + 1e-9 < self.rate {
            return false;
        }
        self.phase = (self.phase - self.rate).min(self.rate);
        let stalled = {
            let mut stall = shared
                .rtde_faults
                .stall_until
                .lock()
                .unwrap_or_else(|e| e.into_inner());
            match *stall {
                Some(until) if Instant::now() < until => true,
                Some(_) => {
                    *stall = None;
                    false
                }
                None => false,
            }
        };
        !stalled
    }
}

async fn send(wr: &mut OwnedWriteHalf, bytes: &[u8]) -> Result<(), ()> {
    if bytes.is_empty() {
        return Ok(());
    }
    match tokio::time::timeout(WRITE_TIMEOUT, wr.write_all(bytes)).await {
        Ok(Ok(())) => Ok(()),
        _ => Err(()),
    }
}

fn release_inputs(shared: &Shared, id: u64) {
    let mut owners = shared
        .input_owners
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    owners.retain(|_, owner| *owner != id);
}

/// Handles every whole package in `buf` (removing them) and appends the replies to `out`.
/// An error means the stream cannot continue (a size field below the header size).
fn handle_packages(
    buf: &mut Vec<u8>,
    session: &mut Session,
    shared: &Shared,
    out: &mut Vec<u8>,
) -> Result<(), CodecError> {
    let mut used = 0;
    let result = loop {
        match rtde::parse(&buf[used..]) {
            Ok((frame, n)) => {
                used += n;
                let code = frame.code;
                match ClientPackage::decode(frame, session.version) {
                    Ok(pkg) => handle(pkg, session, shared, out),
                    Err(e) => {
                        tracing::warn!(connection = session.id, error = %e, code, "bad RTDE package");
                        refuse(code, session, shared, out);
                    }
                }
            }
            Err(CodecError::Incomplete) => break Ok(()),
            Err(e) => break Err(e),
        }
    };
    buf.drain(..used);
    result
}

fn reply(p: ControllerPackage, version: ProtocolVersion, out: &mut Vec<u8>) {
    if let Err(e) = p.encode(version, out) {
        tracing::error!(error = %e, "encoding an RTDE reply");
    }
}

/// The one reply to a request that could not be decoded.
fn refuse(code: u8, session: &Session, shared: &Shared, out: &mut Vec<u8>) {
    let v = session.version;
    let p = match rtde::PackageType::from_u8(code) {
        Some(rtde::PackageType::GetUrControlVersion) => {
            ControllerPackage::UrControlVersion(shared.version())
        }
        Some(rtde::PackageType::RequestProtocolVersion) => {
            ControllerPackage::ProtocolVersionReply(RequestProtocolVersionReply { accepted: false })
        }
        Some(rtde::PackageType::SetupOutputs) => {
            ControllerPackage::SetupOutputsReply(SetupOutputsReply {
                recipe_id: (v >= ProtocolVersion::V2).then_some(0),
                types: Vec::new(),
            })
        }
        Some(rtde::PackageType::SetupInputs) => {
            ControllerPackage::SetupInputsReply(SetupInputsReply {
                recipe_id: 0,
                types: Vec::new(),
            })
        }
        Some(rtde::PackageType::Start) => {
            ControllerPackage::StartReply(StartReply { accepted: false })
        }
        Some(rtde::PackageType::Pause) => {
            ControllerPackage::PauseReply(PauseReply { accepted: false })
        }
        _ => return,
    };
    reply(p, v, out);
}

fn handle(pkg: ClientPackage, session: &mut Session, shared: &Shared, out: &mut Vec<u8>) {
    let v = session.version;
    match pkg {
        ClientPackage::RequestProtocolVersion(r) => {
            let accepted = match ProtocolVersion::from_u16(r.version) {
                Some(pv) => {
                    session.version = pv;
                    true
                }
                None => false,
            };
            reply(
                ControllerPackage::ProtocolVersionReply(RequestProtocolVersionReply { accepted }),
                v,
                out,
            );
        }
        ClientPackage::GetUrControlVersion(_) => {
            reply(
                ControllerPackage::UrControlVersion(shared.version()),
                v,
                out,
            );
        }
        ClientPackage::SetupOutputs(req) => {
            let frequency = req.frequency.unwrap_or(session.max_frequency);
            let mut types = Vec::with_capacity(req.names.len());
            let mut fields = Vec::with_capacity(req.names.len());
            let mut sources = Vec::with_capacity(req.names.len());
            for name in &req.names {
                match rtde::field_type(name)
                    .and_then(|ty| output_source(name, ty, shared.model).map(|src| (ty, src)))
                {
                    Some((ty, src)) => {
                        types.push(FieldStatus::Type(ty));
                        fields.push(RecipeField {
                            name: name.clone(),
                            ty,
                        });
                        sources.push(src);
                    }
                    None => types.push(FieldStatus::NotFound),
                }
            }
            let ok = !fields.is_empty()
                && fields.len() == req.names.len()
                && frequency.is_finite()
                && frequency > 0.0;
            session.streaming = false;
            if ok {
                session.output_recipe_id = session.output_recipe_id.wrapping_add(1).max(1);
                let recipe = Recipe::from_fields(fields);
                let values = recipe.zero_values();
                session.outputs = Some(Outputs {
                    recipe,
                    sources,
                    values,
                    frequency: frequency.min(session.max_frequency),
                });
            } else {
                session.outputs = None;
            }
            let recipe_id =
                (v >= ProtocolVersion::V2).then_some(if ok { session.output_recipe_id } else { 0 });
            reply(
                ControllerPackage::SetupOutputsReply(SetupOutputsReply { recipe_id, types }),
                v,
                out,
            );
        }
        ClientPackage::SetupInputs(req) => {
            let mut types = Vec::with_capacity(req.names.len());
            let mut sinks = Vec::with_capacity(req.names.len());
            let mut fields = Vec::with_capacity(req.names.len());
            {
                let owners = shared
                    .input_owners
                    .lock()
                    .unwrap_or_else(|e| e.into_inner());
                for name in &req.names {
                    match (rtde::field_type(name), input_source(name)) {
                        (Some(ty), Some(sink)) => {
                            if owners.get(name).is_some_and(|o| *o != session.id) {
                                types.push(FieldStatus::InUse);
                            } else {
                                types.push(FieldStatus::Type(ty));
                                sinks.push(sink);
                                fields.push(RecipeField {
                                    name: name.clone(),
                                    ty,
                                });
                            }
                        }
                        _ => types.push(FieldStatus::NotFound),
                    }
                }
            }
            let ok =
                !fields.is_empty() && fields.len() == req.names.len() && session.inputs.len() < 255;
            let recipe_id = if ok {
                let mut owners = shared
                    .input_owners
                    .lock()
                    .unwrap_or_else(|e| e.into_inner());
                for f in &fields {
                    owners.insert(f.name.clone(), session.id);
                }
                let recipe = Recipe::from_fields(fields);
                let values = recipe.zero_values();
                session.inputs.push(Inputs {
                    recipe,
                    sinks,
                    values,
                });
                session.inputs.len() as u8
            } else {
                0
            };
            reply(
                ControllerPackage::SetupInputsReply(SetupInputsReply { recipe_id, types }),
                v,
                out,
            );
        }
        ClientPackage::Start(_) => {
            let accepted = session.outputs.is_some();
            if accepted {
                session.streaming = true;
                // The first package goes out on the next tick.
                session.phase = session.rate
                    - session
                        .outputs
                        .as_ref()
                        .map_or(session.rate, |o| o.frequency);
                session.last_tick = shared.state.borrow().tick;
            }
            reply(
                ControllerPackage::StartReply(StartReply { accepted }),
                v,
                out,
            );
        }
        ClientPackage::Pause(_) => {
            session.streaming = false;
            reply(
                ControllerPackage::PauseReply(PauseReply { accepted: true }),
                v,
                out,
            );
        }
        ClientPackage::Data(pkg) => {
            let Some(id) = pkg.recipe_id else { return };
            let Some(inputs) = (id as usize)
                .checked_sub(1)
                .and_then(|i| session.inputs.get_mut(i))
            else {
                tracing::debug!(
                    connection = session.id,
                    id,
                    "data package for an unknown input recipe"
                );
                return;
            };
            if let Err(e) = inputs.recipe.decode_into(&pkg.values, &mut inputs.values) {
                tracing::debug!(connection = session.id, error = %e, "bad input data package");
                return;
            }
            apply_inputs(&mut shared.controller(), &inputs.sinks, &inputs.values);
        }
        ClientPackage::TextMessage(m) => {
            tracing::info!(connection = session.id, source = %m.source, "client message: {}", m.message);
        }
        ClientPackage::Unknown { code, .. } => {
            tracing::debug!(
                connection = session.id,
                code,
                "unknown RTDE package type ignored"
            );
        }
    }
}

fn apply_inputs(c: &mut Controller, sinks: &[In], values: &[Value]) {
    let mut std_mask: Option<u8> = None;
    let mut conf_mask: Option<u8> = None;
    let mut tool_mask: Option<u8> = None;
    let mut slider_mask = None;
    for (sink, v) in sinks.iter().zip(values) {
        match (sink, v) {
            (In::StandardDigitalOutputMask, Value::Uint8(m)) => std_mask = Some(*m),
            (In::ConfigurableDigitalOutputMask, Value::Uint8(m)) => conf_mask = Some(*m),
            (In::ToolDigitalOutputMask, Value::Uint8(m)) => tool_mask = Some(*m),
            (In::SpeedSliderMask, Value::Uint32(m)) => slider_mask = Some(*m),
            _ => {}
        }
    }
    for (sink, v) in sinks.iter().zip(values) {
        match (*sink, *v) {
            (In::InputBits(base), Value::Uint32(bits)) => {
                let regs = c.registers_mut();
                regs.input_bits =
                    (regs.input_bits & !(0xffff_ffffu128 << base)) | (u128::from(bits) << base);
            }
            (In::InputBit(n), Value::Bool(b)) => {
                let regs = c.registers_mut();
                if b {
                    regs.input_bits |= 1 << n;
                } else {
                    regs.input_bits &= !(1 << n);
                }
            }
            (In::InputInt(n), Value::Int32(x)) => {
                c.registers_mut().input_int[n] = x;
                c.note_input_int(n);
            }
            (In::InputDouble(n), Value::Double(x)) => c.registers_mut().input_double[n] = x,
            (In::SpeedSliderFraction, Value::Double(f))
                if slider_mask.unwrap_or(1) & 1 == 1 && f.is_finite() =>
            {
                c.io_mut().speed_slider_fraction = f.clamp(0.0, 1.0);
            }
            (In::StandardDigitalOutput, Value::Uint8(x)) => {
                let m = std_mask.unwrap_or(0xff);
                let io = c.io_mut();
                io.standard_digital_output = (io.standard_digital_output & !m) | (x & m);
            }
            (In::ConfigurableDigitalOutput, Value::Uint8(x)) => {
                let m = conf_mask.unwrap_or(0xff);
                let io = c.io_mut();
                io.configurable_digital_output = (io.configurable_digital_output & !m) | (x & m);
            }
            (In::ToolDigitalOutput, Value::Uint8(x)) => {
                let m = tool_mask.unwrap_or(0x03);
                let io = c.io_mut();
                io.tool_digital_output = (io.tool_digital_output & !m) | (x & m);
            }
            (In::StandardAnalogOutput(i), Value::Double(x)) if x.is_finite() => {
                c.io_mut().standard_analog_output[i] = x;
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_standard_name_is_an_output_an_input_or_not_found() {
        let mut outputs = 0;
        let s = crate::sim::Controller::new(&crate::sim::SimConfig::new(RobotModel::Ur3e))
            .unwrap()
            .snapshot();
        for (name, ty) in rtde::FIELDS {
            let out = output_source(name, *ty, RobotModel::Ur3e);
            let inp = input_source(name);
            assert!(
                out.is_some() || inp.is_some() || *name == "actual_current_as_torque",
                "{name}"
            );
            if let Some(o) = out {
                outputs += 1;
                // The value has the field's type.
                assert_eq!(o.value(&s).rtde_type(), *ty, "{name}");
            }
        }
        assert!(outputs > 300);
        assert!(output_source("ft_raw_wrench", RtdeType::Vector6d, RobotModel::Ur3).is_none());
        assert!(output_source("speed_slider_mask", RtdeType::Uint32, RobotModel::Ur3).is_none());
        assert_eq!(input_source("input_bit_register_63"), None);
        assert_eq!(input_source("input_int_register_48"), None);
    }
}
