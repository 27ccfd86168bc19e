//! The MAVLink output against pymavlink: the committed fixture (`tools/mavlink_fixture.py`)
//! holds pymavlink's bytes for a heartbeat and three commands; lifebuoy's encoder must write
//! the same bytes, and the `mavlink` crate must decode them back to the intended fields.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may unwrap

use lifebuoy::FrameRecord;
use lifebuoy::autopilot::{MavlinkEncoder, MavlinkIds, MavlinkLink};
use mavlink::dialects::common::{MavFrame, MavMessage, MavType, PositionTargetTypemask};

fn fixture() -> Vec<(String, u8, Vec<u8>)> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/mavlink/commands.txt"
    );
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let mut parts = l.split_whitespace();
            let name = parts.next().unwrap().to_string();
            let seq = parts.next().unwrap().parse().unwrap();
            let hex = parts.next().unwrap();
            let bytes = (0..hex.len())
                .step_by(2)
                .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
                .collect();
            (name, seq, bytes)
        })
        .collect()
}

/// The records of tools/mavlink_fixture.py's COMMANDS.
fn record(name: &str) -> FrameRecord {
    let (t_s, speed_mps, heading_deg) = match name {
        "full_left" => (1.25, 5.0, Some(-17.21)),
        "coast_right" => (2.0, 1.0, Some(4.5)),
        "lost_hold_course" => (3.5, 1.0, None),
        other => panic!("unknown fixture case {other}"),
    };
    FrameRecord {
        t_s,
        speed_mps,
        heading_deg,
        ..FrameRecord::default()
    }
}

#[test]
fn frames_equal_pymavlinks_bytes_and_decode_back() {
    let cases = fixture();
    assert_eq!(cases.len(), 4);
    let mut encoder = MavlinkEncoder::new(MavlinkIds::default());
    for (name, seq, expected) in &cases {
        let ours = if name == "heartbeat" {
            encoder.heartbeat()
        } else {
            encoder.command(&record(name))
        };
        assert_eq!(&ours, expected, "{name} (seq {seq})");
        let mut reader = mavlink::MavlinkReader::new(std::io::Cursor::new(ours));
        let (header, message) = reader.read_any_message::<MavMessage>().unwrap();
        assert_eq!((header.system_id, header.component_id), (1, 191));
        assert_eq!(header.sequence, *seq);
        match message {
            MavMessage::HEARTBEAT(h) => {
                assert_eq!(name, "heartbeat");
                assert_eq!(h.mavtype, MavType::MAV_TYPE_ONBOARD_CONTROLLER);
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(t) => {
                let r = record(name);
                assert_eq!(t.vx, r.speed_mps as f32);
                assert_eq!((t.vy, t.vz), (0.0, 0.0));
                #[allow(deprecated)]
                let body = MavFrame::MAV_FRAME_BODY_OFFSET_NED;
                assert_eq!(t.coordinate_frame, body);
                assert_eq!((t.target_system, t.target_component), (1, 1));
                assert_eq!(t.time_boot_ms, (r.t_s * 1000.0) as u32);
                let yaw_ignored = t
                    .type_mask
                    .contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE);
                match r.heading_deg {
                    Some(h) => {
                        assert!(!yaw_ignored);
                        assert!((f64::from(t.yaw).to_degrees() - h).abs() < 1e-5);
                    }
                    None => assert!(yaw_ignored && t.yaw_rate == 0.0),
                }
                assert!(
                    !t.type_mask
                        .contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE)
                );
            }
            other => panic!("unexpected {other:?}"),
        }
    }
}

#[test]
fn the_link_sends_a_heartbeat_then_commands_over_udp() {
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    socket
        .set_read_timeout(Some(std::time::Duration::from_secs(10)))
        .unwrap();
    let mut link =
        MavlinkLink::connect(socket.local_addr().unwrap(), MavlinkIds::default()).unwrap();
    for name in ["full_left", "coast_right"] {
        link.send(&record(name)).unwrap();
    }
    let cases = fixture();
    let mut buf = [0u8; 512];
    // A heartbeat (the first send), then both commands; no second heartbeat within 1 s.
    for (name, _, expected) in &cases[..3] {
        let n = socket.recv(&mut buf).unwrap();
        assert_eq!(&buf[..n], &expected[..], "{name}");
    }
    // Non-finite speeds and headings never reach the wire as NaN.
    let mut encoder = MavlinkEncoder::new(MavlinkIds::default());
    let bad = FrameRecord {
        speed_mps: f64::NAN,
        heading_deg: Some(f64::INFINITY),
        t_s: -5.0,
        ..FrameRecord::default()
    };
    let bytes = encoder.command(&bad);
    let mut reader = mavlink::MavlinkReader::new(std::io::Cursor::new(bytes));
    let (_, message) = reader.read_any_message::<MavMessage>().unwrap();
    let MavMessage::SET_POSITION_TARGET_LOCAL_NED(t) = message else {
        panic!("not a target")
    };
    assert_eq!((t.vx, t.yaw, t.time_boot_ms), (0.0, 0.0, 0));
}
