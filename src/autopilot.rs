//! The rescue loop's commands as MAVLink 2 for an ArduPilot or PX4 surface vehicle in guided
//! (offboard) mode, over UDP.
//!
//! Each record becomes a `SET_POSITION_TARGET_LOCAL_NED` (#84) in `MAV_FRAME_BODY_OFFSET_NED`:
//! forward velocity `vx` = the commanded speed (`vy = vz = 0`), position and acceleration
//! ignored, and either `yaw` = the relative heading in radians (positive = right, as in NED;
//! yaw rate ignored) or, when the record has no heading (no target yet, or the lost-target
//! safe command: hold the course), yaw ignored and `yaw_rate = 0`. This message, rather than
//! `MANUAL_CONTROL` or `RC_CHANNELS_OVERRIDE`, because it states a speed in m/s and a heading
//! the autopilot's own controllers then hold, it is the guided-mode target both ArduPilot Rover
//! and PX4 accept, and the autopilot's failsafes (a stale target times out) stay in charge.
//! A `HEARTBEAT` from an onboard controller (`MAV_TYPE_ONBOARD_CONTROLLER`,
//! `MAV_COMP_ID_ONBOARD_COMPUTER`) goes out at 1 Hz. The bytes equal pymavlink's for the same
//! fields (`tools/mavlink_fixture.py`, `tests/mavlink.rs`).

use std::net::{ToSocketAddrs, UdpSocket};
use std::time::{Duration, Instant};

use mavlink::MavHeader;
use mavlink::dialects::common::{
    HEARTBEAT_DATA, MavAutopilot, MavFrame, MavMessage, MavModeFlag, MavState, MavType,
    PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
};

use crate::live::FrameRecord;

/// Who sends and who receives the messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MavlinkIds {
    /// Our system id (default 1: the vehicle's, as a companion computer).
    pub system_id: u8,
    /// Our component id (default 191, `MAV_COMP_ID_ONBOARD_COMPUTER`).
    pub component_id: u8,
    /// The autopilot's system id (default 1).
    pub target_system: u8,
    /// The autopilot's component id (default 1, `MAV_COMP_ID_AUTOPILOT1`).
    pub target_component: u8,
}

impl Default for MavlinkIds {
    fn default() -> Self {
        Self {
            system_id: 1,
            component_id: 191,
            target_system: 1,
            target_component: 1,
        }
    }
}

/// Encodes heartbeats and commands as MAVLink 2 frames with a running sequence number.
#[derive(Debug, Clone)]
pub struct MavlinkEncoder {
    ids: MavlinkIds,
    sequence: u8,
}

impl MavlinkEncoder {
    /// An encoder whose first frame has sequence number 0.
    pub fn new(ids: MavlinkIds) -> Self {
        Self { ids, sequence: 0 }
    }

    fn frame(&mut self, message: &MavMessage) -> Vec<u8> {
        let header = MavHeader {
            system_id: self.ids.system_id,
            component_id: self.ids.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        let mut bytes = Vec::with_capacity(64);
        // Writing into a Vec cannot fail.
        let _ = mavlink::write_v2_msg(&mut bytes, header, message);
        bytes
    }

    /// A `HEARTBEAT` of an active onboard controller.
    pub fn heartbeat(&mut self) -> Vec<u8> {
        self.frame(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }))
    }

    /// The guided-mode target for one record (see the [module documentation](self)).
    pub fn command(&mut self, record: &FrameRecord) -> Vec<u8> {
        let target = velocity_heading_target(self.ids, record);
        self.frame(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(target))
    }
}

/// The `SET_POSITION_TARGET_LOCAL_NED` fields for a record.
pub fn velocity_heading_target(
    ids: MavlinkIds,
    record: &FrameRecord,
) -> SET_POSITION_TARGET_LOCAL_NED_DATA {
    let ignore = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE;
    let (yaw, type_mask) = match record.heading_deg.filter(|h| h.is_finite()) {
        Some(heading) => (
            heading.to_radians() as f32,
            ignore | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
        ),
        None => (
            0.0,
            ignore | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE,
        ),
    };
    let speed = if record.speed_mps.is_finite() {
        record.speed_mps as f32
    } else {
        0.0
    };
    SET_POSITION_TARGET_LOCAL_NED_DATA {
        // Saturating: a negative or huge timestamp cannot wrap.
        time_boot_ms: (record.t_s * 1000.0)
            .round()
            .clamp(0.0, f64::from(u32::MAX)) as u32,
        x: 0.0,
        y: 0.0,
        z: 0.0,
        vx: speed,
        vy: 0.0,
        vz: 0.0,
        afx: 0.0,
        afy: 0.0,
        afz: 0.0,
        yaw,
        yaw_rate: 0.0,
        type_mask,
        target_system: ids.target_system,
        target_component: ids.target_component,
        // Deprecated in common.xml for MAV_FRAME_BODY_FRD, but BODY_OFFSET_NED is the body frame
        // ArduPilot Rover's guided mode accepts for this message (and PX4 still maps it).
        #[allow(deprecated)]
        coordinate_frame: MavFrame::MAV_FRAME_BODY_OFFSET_NED,
    }
}

/// MAVLink 2 over UDP to an autopilot (or a router such as mavlink-router, or SITL's
/// `udp:…:14550`): a heartbeat at 1 Hz and one command per record.
#[derive(Debug)]
pub struct MavlinkLink {
    socket: UdpSocket,
    encoder: MavlinkEncoder,
    last_heartbeat: Option<Instant>,
}

impl MavlinkLink {
    /// A link from an ephemeral local port to `addr` (`HOST:PORT`).
    pub fn connect(addr: impl ToSocketAddrs, ids: MavlinkIds) -> std::io::Result<Self> {
        let socket = UdpSocket::bind("0.0.0.0:0")?;
        socket.connect(addr)?;
        Ok(Self {
            socket,
            encoder: MavlinkEncoder::new(ids),
            last_heartbeat: None,
        })
    }

    /// Sends the heartbeat when one is due, then the record's command.
    pub fn send(&mut self, record: &FrameRecord) -> std::io::Result<()> {
        if self
            .last_heartbeat
            .is_none_or(|t| t.elapsed() >= Duration::from_secs(1))
        {
            self.last_heartbeat = Some(Instant::now());
            self.socket.send(&self.encoder.heartbeat())?;
        }
        self.socket.send(&self.encoder.command(record))?;
        Ok(())
    }
}
