//! Property round trips of every package type, both directions and both protocol versions,
//! and stream splitting at arbitrary read boundaries.

use hp_rtde::primary::{
    self, ErrorCodeMessage, JointData, JointState, KeyMessage, KinematicsInfo, ParseMode,
    PrimaryPackage, ReportLevel, RobotMessage, RobotMessageBody, RobotModeData, RobotState,
    RuntimeExceptionMessage, SubPackage, VersionMessage,
};
use hp_rtde::rtde::{
    self, ClientPackage, ControllerPackage, DataPackage, FieldStatus, GetUrControlVersion,
    MessageLevel, Pause, PauseReply, ProtocolVersion, Recipe, RequestProtocolVersion,
    RequestProtocolVersionReply, RtdeType, SetupInputs, SetupInputsReply, SetupOutputs,
    SetupOutputsReply, Start, StartReply, TextMessage, UrControlVersion, Value, FIELDS,
};
use proptest::prelude::*;

fn version() -> impl Strategy<Value = ProtocolVersion> {
    prop_oneof![Just(ProtocolVersion::V1), Just(ProtocolVersion::V2)]
}

fn name() -> impl Strategy<Value = String> {
    (0..FIELDS.len()).prop_map(|i| FIELDS[i].0.to_string())
}

fn status() -> impl Strategy<Value = FieldStatus> {
    prop_oneof![
        (0..RtdeType::ALL.len()).prop_map(|i| FieldStatus::Type(RtdeType::ALL[i])),
        Just(FieldStatus::NotFound),
        Just(FieldStatus::InUse),
    ]
}

fn short_text() -> impl Strategy<Value = String> {
    "[ -~]{0,60}"
}

fn level() -> impl Strategy<Value = MessageLevel> {
    any::<u8>().prop_map(MessageLevel::from_u8)
}

fn text_message(v: ProtocolVersion) -> impl Strategy<Value = TextMessage> {
    (short_text(), short_text(), level()).prop_map(move |(message, source, level)| TextMessage {
        message,
        source: if v == ProtocolVersion::V1 {
            String::new()
        } else {
            source
        },
        level,
    })
}

fn finite() -> impl Strategy<Value = f64> {
    -1e6..1e6f64
}

fn client_package(v: ProtocolVersion) -> impl Strategy<Value = ClientPackage> {
    let v2 = v == ProtocolVersion::V2;
    prop_oneof![
        any::<u16>().prop_map(|version| ClientPackage::RequestProtocolVersion(
            RequestProtocolVersion { version }
        )),
        Just(ClientPackage::GetUrControlVersion(GetUrControlVersion)),
        text_message(v).prop_map(ClientPackage::TextMessage),
        (finite(), prop::collection::vec(name(), 0..20)).prop_map(move |(f, names)| {
            ClientPackage::SetupOutputs(SetupOutputs {
                frequency: v2.then_some(f),
                names,
            })
        }),
        prop::collection::vec(name(), 0..20)
            .prop_map(|names| ClientPackage::SetupInputs(SetupInputs { names })),
        Just(ClientPackage::Start(Start)),
        Just(ClientPackage::Pause(Pause)),
        (any::<u8>(), prop::collection::vec(any::<u8>(), 0..300)).prop_map(|(id, values)| {
            ClientPackage::Data(DataPackage {
                recipe_id: Some(id),
                values,
            })
        }),
    ]
}

fn controller_package(v: ProtocolVersion) -> impl Strategy<Value = ControllerPackage> {
    let v2 = v == ProtocolVersion::V2;
    prop_oneof![
        any::<bool>().prop_map(|accepted| ControllerPackage::ProtocolVersionReply(
            RequestProtocolVersionReply { accepted }
        )),
        any::<[u32; 4]>().prop_map(|[major, minor, bugfix, build]| {
            ControllerPackage::UrControlVersion(UrControlVersion {
                major,
                minor,
                bugfix,
                build,
            })
        }),
        text_message(v).prop_map(ControllerPackage::TextMessage),
        (any::<u8>(), prop::collection::vec(status(), 0..20)).prop_map(move |(id, types)| {
            ControllerPackage::SetupOutputsReply(SetupOutputsReply {
                recipe_id: v2.then_some(id),
                types,
            })
        }),
        (any::<u8>(), prop::collection::vec(status(), 0..20)).prop_map(|(recipe_id, types)| {
            ControllerPackage::SetupInputsReply(SetupInputsReply { recipe_id, types })
        }),
        any::<bool>().prop_map(|accepted| ControllerPackage::StartReply(StartReply { accepted })),
        any::<bool>().prop_map(|accepted| ControllerPackage::PauseReply(PauseReply { accepted })),
        (any::<u8>(), prop::collection::vec(any::<u8>(), 0..300)).prop_map(move |(id, values)| {
            ControllerPackage::Data(DataPackage {
                recipe_id: v2.then_some(id),
                values,
            })
        }),
    ]
}

/// Feeds `wire` in chunks of the given sizes, as TCP may deliver it, and collects frames.
fn split_stream(wire: &[u8], chunks: &[usize]) -> Vec<(u8, Vec<u8>)> {
    let mut buf = Vec::new();
    let mut out = Vec::new();
    let mut pos = 0;
    let mut i = 0;
    while pos < wire.len() {
        let n = chunks[i % chunks.len()].min(wire.len() - pos);
        i += 1;
        buf.extend_from_slice(&wire[pos..pos + n]);
        pos += n;
        loop {
            match rtde::parse(&buf) {
                Ok((f, used)) => {
                    out.push((f.code, f.payload.to_vec()));
                    buf.drain(..used);
                }
                Err(hp_rtde::Error::Incomplete) => break,
                Err(e) => panic!("{e}"),
            }
        }
    }
    assert!(buf.is_empty());
    out
}

proptest! {
    #[test]
    fn client_packages_round_trip((v, pkgs) in version().prop_flat_map(|v| (Just(v), prop::collection::vec(client_package(v), 1..8))),
                                  chunks in prop::collection::vec(1usize..64, 1..5)) {
        let mut wire = Vec::new();
        for p in &pkgs {
            p.encode(v, &mut wire).unwrap();
        }
        let frames = split_stream(&wire, &chunks);
        prop_assert_eq!(frames.len(), pkgs.len());
        for ((code, payload), p) in frames.iter().zip(&pkgs) {
            let frame = rtde::Frame { code: *code, payload };
            prop_assert_eq!(&ClientPackage::decode(frame, v).unwrap(), p);
        }
    }

    #[test]
    fn controller_packages_round_trip((v, pkgs) in version().prop_flat_map(|v| (Just(v), prop::collection::vec(controller_package(v), 1..8))),
                                      chunks in prop::collection::vec(1usize..64, 1..5)) {
        let mut wire = Vec::new();
        for p in &pkgs {
            p.encode(v, &mut wire).unwrap();
        }
        let frames = split_stream(&wire, &chunks);
        prop_assert_eq!(frames.len(), pkgs.len());
        for ((code, payload), p) in frames.iter().zip(&pkgs) {
            let frame = rtde::Frame { code: *code, payload };
            prop_assert_eq!(&ControllerPackage::decode(frame, v).unwrap(), p);
        }
    }

    #[test]
    fn recipe_values_round_trip(idx in prop::collection::vec(0..FIELDS.len(), 1..60), seed in any::<u64>()) {
        let names: Vec<&str> = idx.iter().map(|i| FIELDS[*i].0).collect();
        let recipe = Recipe::from_names(&names).unwrap();
        let mut x = seed;
        let mut next = || { x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407); x };
        let values: Vec<Value> = recipe.fields().iter().map(|f| match f.ty {
            RtdeType::Bool => Value::Bool(next() & 1 == 1),
            RtdeType::Uint8 => Value::Uint8(next() as u8),
            RtdeType::Uint32 => Value::Uint32(next() as u32),
            RtdeType::Uint64 => Value::Uint64(next()),
            RtdeType::Int32 => Value::Int32(next() as i32),
            RtdeType::Double => Value::Double((next() as i64) as f64 / 7.0),
            RtdeType::Vector3d => Value::Vector3d([0.0, 1.5, -((next() % 100) as f64)]),
            RtdeType::Vector6d => Value::Vector6d(std::array::from_fn(|i| i as f64 * 0.25 - (next() % 9) as f64)),
            RtdeType::Vector6Int32 => Value::Vector6Int32(std::array::from_fn(|_| next() as i32)),
            RtdeType::Vector6Uint32 => Value::Vector6Uint32(std::array::from_fn(|_| next() as u32)),
        }).collect();
        let mut wire = Vec::new();
        rtde::encode_data(Some(1), &recipe, &values, &mut wire).unwrap();
        let (frame, _) = rtde::parse(&wire).unwrap();
        let (id, bytes) = rtde::split_data(frame.payload, true).unwrap();
        prop_assert_eq!(id, Some(1));
        let mut out = recipe.zero_values();
        recipe.decode_into(bytes, &mut out).unwrap();
        prop_assert_eq!(out, values);
    }

    #[test]
    fn primary_packages_round_trip(pkgs in prop::collection::vec(primary_package(), 1..6),
                                   chunk in 1usize..200) {
        let mut wire = Vec::new();
        for p in &pkgs {
            p.encode(&mut wire).unwrap();
        }
        let mut buf = Vec::new();
        let mut got = Vec::new();
        for c in wire.chunks(chunk) {
            buf.extend_from_slice(c);
            loop {
                match primary::parse_primary(&buf) {
                    Ok((f, used)) => {
                        got.push(PrimaryPackage::decode(f, ParseMode::Strict).unwrap());
                        buf.drain(..used);
                    }
                    Err(hp_rtde::Error::Incomplete) => break,
                    Err(e) => panic!("{e}"),
                }
            }
        }
        prop_assert_eq!(got, pkgs);
    }
}

fn primary_package() -> impl Strategy<Value = PrimaryPackage> {
    let msg_body = prop_oneof![
        short_text().prop_map(RobotMessageBody::Text),
        (
            "[A-Za-z]{0,20}",
            any::<u8>(),
            any::<u8>(),
            any::<i32>(),
            any::<i32>(),
            short_text()
        )
            .prop_map(|(project_name, major, minor, bugfix, build, build_date)| {
                RobotMessageBody::Version(VersionMessage {
                    project_name,
                    major,
                    minor,
                    bugfix,
                    build,
                    build_date,
                })
            }),
        (
            any::<i32>(),
            any::<i32>(),
            any::<i32>(),
            any::<u8>(),
            any::<u32>(),
            short_text()
        )
            .prop_map(|(code, argument, l, data_type, data, text)| {
                RobotMessageBody::ErrorCode(ErrorCodeMessage {
                    code,
                    argument,
                    level: ReportLevel::from_i32(l),
                    data_type,
                    data,
                    text,
                })
            }),
        (any::<i32>(), any::<i32>(), short_text(), short_text()).prop_map(
            |(code, argument, title, text)| RobotMessageBody::Key(KeyMessage {
                code,
                argument,
                title,
                text
            })
        ),
        (any::<u32>(), any::<u32>(), short_text()).prop_map(|(line, column, text)| {
            RobotMessageBody::RuntimeException(RuntimeExceptionMessage { line, column, text })
        }),
    ];
    let sub = prop_oneof![
        (
            any::<u64>(),
            any::<[bool; 7]>(),
            -1i32..9,
            any::<u8>(),
            finite(),
            finite(),
            finite(),
            any::<Option<u8>>()
        )
            .prop_map(|(timestamp, b, mode, control_mode, a, s, l, reserved)| {
                SubPackage::RobotModeData(RobotModeData {
                    timestamp,
                    real_robot_connected: b[0],
                    real_robot_enabled: b[1],
                    robot_power_on: b[2],
                    emergency_stopped: b[3],
                    protective_stopped: b[4],
                    program_running: b[5],
                    program_paused: b[6],
                    robot_mode: hp_rtde::modes::RobotMode::from_value(mode),
                    control_mode,
                    target_speed_fraction: a,
                    speed_scaling: s,
                    target_speed_fraction_limit: l,
                    reserved,
                })
            }),
        (finite(), -1000.0..1000.0f32, any::<u8>()).prop_map(|(q, c, m)| SubPackage::JointData(
            JointData {
                joints: std::array::from_fn(|i| JointState {
                    q_actual: q + i as f64,
                    q_target: q,
                    qd_actual: -q,
                    current: c,
                    voltage: 48.0,
                    motor_temperature: c,
                    micro_temperature: 0.0,
                    joint_mode: m
                }),
            }
        )),
        (any::<[u32; 6]>(), finite(), any::<u32>()).prop_map(
            |(checksum, x, calibration_status)| {
                let mut k = KinematicsInfo::from_dh(&hp_arm::DhParams::ur3e());
                k.checksum = checksum;
                k.dh_theta[2] = x;
                k.calibration_status = calibration_status;
                SubPackage::KinematicsInfo(k)
            }
        ),
        (13u8..250, prop::collection::vec(any::<u8>(), 0..50))
            .prop_map(|(kind, body)| SubPackage::Unknown { kind, body }),
    ];
    prop_oneof![
        (any::<u64>(), any::<i8>(), msg_body).prop_map(|(timestamp, source, body)| {
            PrimaryPackage::RobotMessage(RobotMessage {
                timestamp,
                source,
                body,
            })
        }),
        prop::collection::vec(sub, 0..6)
            .prop_map(|sub_packages| PrimaryPackage::RobotState(RobotState { sub_packages })),
        (
            prop_oneof![Just(5u8), Just(22u8), Just(25u8)],
            prop::collection::vec(any::<u8>(), 0..40)
        )
            .prop_map(|(code, payload)| PrimaryPackage::Unknown { code, payload }),
    ]
}

/// The ur_rtde 1.6.5 RTDEReceiveInterface handshake as observed on the wire, decoded by the
/// server side of the codec, answered, and the answers decoded by the client side.
#[test]
fn ur_rtde_receive_handshake_golden_bytes() {
    let mut client = Vec::new();
    client.extend_from_slice(&[0x00, 0x05, 0x56, 0x00, 0x02]); // V(2)
    client.extend_from_slice(&[0x00, 0x03, 0x76]); // v
    client.extend_from_slice(&[0x00, 0x03, 0x76]); // v again (setupRecipes)
    let names = b"timestamp,actual_q,";
    client.extend_from_slice(&((3 + 8 + names.len()) as u16).to_be_bytes());
    client.push(b'O');
    client.extend_from_slice(&[0x40, 0x7F, 0x40, 0, 0, 0, 0, 0]);
    client.extend_from_slice(names);
    client.extend_from_slice(&[0x00, 0x03, 0x53]); // S

    let mut buf = &client[..];
    let mut got = Vec::new();
    while !buf.is_empty() {
        let (f, used) = rtde::parse(buf).unwrap();
        got.push(ClientPackage::decode(f, ProtocolVersion::V2).unwrap());
        buf = &buf[used..];
    }
    assert_eq!(
        got,
        vec![
            ClientPackage::RequestProtocolVersion(RequestProtocolVersion { version: 2 }),
            ClientPackage::GetUrControlVersion(GetUrControlVersion),
            ClientPackage::GetUrControlVersion(GetUrControlVersion),
            ClientPackage::SetupOutputs(SetupOutputs {
                frequency: Some(500.0),
                names: vec!["timestamp".into(), "actual_q".into()],
            }),
            ClientPackage::Start(Start),
        ]
    );
    // The server's O reply, byte for byte.
    let mut reply = Vec::new();
    SetupOutputsReply {
        recipe_id: Some(1),
        types: vec![
            FieldStatus::Type(RtdeType::Double),
            FieldStatus::Type(RtdeType::Vector6d),
        ],
    }
    .encode(&mut reply)
    .unwrap();
    assert_eq!(reply, b"\x00\x13O\x01DOUBLE,VECTOR6D");
}

/// The [PY] client with `control_loop_configuration.xml` and URCL's `rtde_client` example
/// send their names without a trailing comma, and URCL adds `timestamp`.
#[test]
fn reference_clients_setup_bytes() {
    let mut out = Vec::new();
    SetupOutputs {
        frequency: Some(125.0),
        names: vec!["actual_q".into(), "timestamp".into()],
    }
    .encode(&mut out)
    .unwrap();
    let mut want = vec![0x00, 0x1D, b'O', 0x40, 0x5F, 0x40, 0, 0, 0, 0, 0];
    want.extend_from_slice(b"actual_q,timestamp");
    assert_eq!(out, want);
    out.clear();
    SetupInputs {
        names: vec!["input_double_register_24".into()],
    }
    .encode(&mut out)
    .unwrap();
    assert_eq!(out, b"\x00\x1bIinput_double_register_24");
}
