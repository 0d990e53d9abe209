//! Byte-literal tests of the primary-interface messages.

use super::*;
use crate::error::Error;

fn frame(bytes: &[u8]) -> PrimaryPackage {
    let (f, used) = parse_primary(bytes).unwrap();
    assert_eq!(used, bytes.len());
    PrimaryPackage::decode(f, ParseMode::Strict).unwrap()
}

fn encode(p: &PrimaryPackage) -> Vec<u8> {
    let mut out = Vec::new();
    p.encode(&mut out).unwrap();
    out
}

#[test]
fn version_message_golden_bytes() {
    let bytes: &[u8] = &[
        0, 0, 0, 0x28, 20, // length 40, ROBOT_MESSAGE
        0, 0, 0, 0, 0, 0, 0, 1, 0xFE, 3, // timestamp 1, source -2, VERSION
        9, b'U', b'R', b'C', b'o', b'n', b't', b'r', b'o', b'l', // project name
        5, 11, 0, 0, 0, 1, 0, 1, 0xA7, 0x1E, // 5.11, bugfix 1, build 108318
        b'A', b'u', b'g', b'2', b'5', // build date
    ];
    let p = frame(bytes);
    let PrimaryPackage::RobotMessage(m) = &p else {
        panic!("{p:?}")
    };
    assert_eq!((m.timestamp, m.source), (1, -2));
    let RobotMessageBody::Version(v) = &m.body else {
        panic!()
    };
    assert_eq!(v.to_string(), "URControl 5.11.1.108318 (Aug25)");
    assert_eq!(encode(&p), bytes);
}

#[test]
fn key_runtime_exception_error_code_text_golden_bytes() {
    let key = RobotMessage::new(RobotMessageBody::Key(KeyMessage::program_started("hp")));
    let bytes = encode(&PrimaryPackage::RobotMessage(key));
    let mut want = vec![
        0, 0, 0, 45, 20, 0, 0, 0, 0, 0, 0, 0, 0, 0xFE, 7, 0, 0, 0, 0, 0, 0, 0, 0, 19,
    ];
    want.extend_from_slice(b"PROGRAM_XXX_STARTEDhp");
    assert_eq!(bytes, want);

    let rte = RobotMessageBody::RuntimeException(RuntimeExceptionMessage {
        line: 3,
        column: 5,
        text: "compile_error_name_not_found:foo".into(),
    });
    let bytes = encode(&PrimaryPackage::RobotMessage(RobotMessage::new(
        rte.clone(),
    )));
    assert_eq!(&bytes[14..24], &[10, 0, 0, 0, 3, 0, 0, 0, 5, b'c']);
    assert!(matches!(frame(&bytes), PrimaryPackage::RobotMessage(m) if m.body == rte));

    let ec = RobotMessageBody::ErrorCode(ErrorCodeMessage {
        code: 210,
        argument: 0,
        level: ReportLevel::Violation,
        data_type: 0,
        data: 0,
        text: "read-only".into(),
    });
    let bytes = encode(&PrimaryPackage::RobotMessage(RobotMessage::new(ec.clone())));
    assert_eq!(
        &bytes[14..30],
        &[6, 0, 0, 0, 210, 0, 0, 0, 0, 0, 0, 0, 3, 0, 0, 0]
    );
    assert!(matches!(frame(&bytes), PrimaryPackage::RobotMessage(m) if m.body == ec));

    let txt = RobotMessageBody::Text("hello".into());
    let bytes = encode(&PrimaryPackage::RobotMessage(RobotMessage::new(
        txt.clone(),
    )));
    assert_eq!(&bytes[..5], &[0, 0, 0, 20, 20]);
    assert!(matches!(frame(&bytes), PrimaryPackage::RobotMessage(m) if m.body == txt));
}

fn sample_state() -> RobotState {
    RobotState {
        sub_packages: vec![
            SubPackage::RobotModeData(RobotModeData {
                timestamp: 123,
                real_robot_connected: true,
                real_robot_enabled: true,
                robot_power_on: true,
                emergency_stopped: false,
                protective_stopped: false,
                program_running: false,
                program_paused: false,
                robot_mode: crate::modes::RobotMode::Running,
                control_mode: 0,
                target_speed_fraction: 1.0,
                speed_scaling: 1.0,
                target_speed_fraction_limit: 1.0,
                reserved: Some(0),
            }),
            SubPackage::JointData(JointData::default()),
            SubPackage::Unknown {
                kind: 3,
                body: vec![1, 2, 3],
            },
            SubPackage::KinematicsInfo(KinematicsInfo::from_dh(&hp_arm::DhParams::ur3())),
        ],
    }
}

#[test]
fn robot_state_sub_packages_by_length() {
    let state = sample_state();
    let bytes = encode(&PrimaryPackage::RobotState(state.clone()));
    // Header, then ROBOT_MODE_DATA: 5 + 42 bytes (e-Series with reserved byte).
    assert_eq!(&bytes[4..10], &[16, 0, 0, 0, 47, 0]);
    // JOINT_DATA: 5 + 6 × 41.
    assert_eq!(&bytes[52..57], &[0, 0, 0, 251, 1]);
    // KINEMATICS_INFO: 5 + 24 + 192 + 4.
    let p = frame(&bytes);
    assert_eq!(p, PrimaryPackage::RobotState(state.clone()));
    let PrimaryPackage::RobotState(s) = p else {
        panic!()
    };
    let dh = s.kinematics_info().unwrap().dh_params().unwrap();
    assert_eq!(dh, hp_arm::DhParams::ur3());
    assert_eq!(
        s.robot_mode_data().unwrap().robot_mode,
        crate::modes::RobotMode::Running
    );
    assert_eq!(s.joint_data().unwrap().q_actual(), [0.0; 6]);
}

#[test]
fn strict_rejects_what_lenient_skips() {
    // JOINT_DATA with 2 extra bytes.
    let mut body = Vec::new();
    JointData::default().encode(&mut body);
    body.extend_from_slice(&[9, 9]);
    let mut payload = ((body.len() + 5) as u32).to_be_bytes().to_vec();
    payload.push(1);
    payload.extend_from_slice(&body);
    assert!(matches!(
        RobotState::decode(&payload, ParseMode::Strict),
        Err(Error::Leftover {
            what: "JOINT_DATA",
            bytes: 2
        })
    ));
    let s = RobotState::decode(&payload, ParseMode::Lenient).unwrap();
    assert!(s.joint_data().is_some());
    // Too short: strict error, lenient keeps it raw.
    let short = [0, 0, 0, 8, 5, 1, 2, 3];
    assert!(RobotState::decode(&short, ParseMode::Strict).is_err());
    let s = RobotState::decode(&short, ParseMode::Lenient).unwrap();
    assert!(matches!(
        &s.sub_packages[0],
        SubPackage::Unknown { kind: 5, .. }
    ));
    // A sub-package length beyond the package is an error in both modes.
    let over = [0, 0, 0, 99, 0, 1];
    assert!(matches!(
        RobotState::decode(&over, ParseMode::Lenient),
        Err(Error::Truncated {
            needed: 94,
            available: 1,
            ..
        })
    ));
    assert!(matches!(
        RobotState::decode(&[0, 0, 0, 2, 0], ParseMode::Lenient),
        Err(Error::BadLength { length: 2, .. })
    ));
}

#[test]
fn non_finite_calibration_is_rejected() {
    let mut k = KinematicsInfo::from_dh(&hp_arm::DhParams::ur3());
    k.dh_a[1] = f64::NAN;
    assert!(matches!(k.dh_params(), Err(Error::Arm(_))));
}
