//! Yaskawa's High-Speed Ethernet Server (HSES), as a YRC1000micro serves it for a MotoMini:
//! UDP port 10040, one request → one reply, little-endian, a 32-byte header.
//!
//! ```text
//! request  "YERC" | 0x0020 u16 | data size u16 | 0x03 | division 1 | ack 0 | request id
//!          | block 0 u32 | "99999999" | command u16 | instance u16 | attribute u8
//!          | service u8 | padding u16 | payload
//! reply    ... same first 24 bytes, ack 1, block 0x8000_0000 ... | service + 0x80 | status
//!          | added-status size (words) | padding | added status u16 | padding | payload
//! ```
//!
//! Facts from Yaskawa's own Wireshark dissector (Yaskawa-Global/HSES_Dissector) and the
//! clients that agree with it (docs/runtime.md, "Yaskawa HSES"). The codec writes into
//! fixed-capacity buffers; [`decode`] never panics on any byte string.

use super::{Gripper, RobotError};

/// The robot-control port.
pub const PORT: u16 = 10040;
/// Header bytes of every datagram.
pub const HEADER_LEN: usize = 32;
/// Most payload bytes a datagram carries.
pub const MAX_PAYLOAD: usize = 479;
/// A whole datagram.
pub type Datagram = heapless::Vec<u8, { HEADER_LEN + MAX_PAYLOAD }>;
/// A reply's payload.
pub type Payload = heapless::Vec<u8, MAX_PAYLOAD>;

/// Command numbers (division 1, robot control).
pub mod cmd {
    /// Alarm data (instance 1 = the latest).
    pub const ALARM: u16 = 0x70;
    /// Status: two words of mode, running, hold, alarm and servo bits.
    pub const STATUS: u16 = 0x72;
    /// Current position (instance 101 = robot 1, Cartesian, base frame).
    pub const POSITION: u16 = 0x75;
    /// One I/O group of 8 signals (instance = the group's number).
    pub const IO: u16 = 0x78;
    /// Alarm reset (instance 1) / error cancel (instance 2).
    pub const RESET: u16 = 0x82;
    /// HOLD (instance 1) / servo power (instance 2): 1 on, 2 off.
    pub const HOLD_SERVO: u16 = 0x83;
    /// Cartesian move (instance 3 = straight, incremental).
    pub const MOVE: u16 = 0x8A;
}

/// Services.
pub mod service {
    /// Get all attributes.
    pub const GET_ALL: u8 = 0x01;
    /// Set all attributes.
    pub const SET_ALL: u8 = 0x02;
    /// Get one attribute.
    pub const GET_SINGLE: u8 = 0x0E;
    /// Set one attribute.
    pub const SET_SINGLE: u8 = 0x10;
}

/// Coordinate frame code of a move: the robot's base frame, the frame positions are read in.
pub const BASE_FRAME: i32 = 16;
/// Position-read instance for robot 1 in Cartesian coordinates.
pub const ROBOT1_CARTESIAN: u16 = 101;
/// Move instance: straight-line, incremental.
pub const MOVE_STRAIGHT_INCREMENTAL: u16 = 3;

/// What mial asks the controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HsesRequest {
    /// Status words.
    Status,
    /// Robot 1's Cartesian position, base frame.
    Position,
    /// The latest alarm.
    Alarm,
    /// Reset alarms.
    ResetAlarm,
    /// HOLD on (stop motion) or off.
    Hold(bool),
    /// Servo power on or off.
    Servo(bool),
    /// Straight incremental move by (dx, dy, dz) mm at `speed` mm/s, base frame.
    MoveBy {
        /// mm.
        dx: f32,
        /// mm.
        dy: f32,
        /// mm.
        dz: f32,
        /// Tip speed, mm/s.
        speed: f32,
    },
    /// Writes I/O group `group` (1: closed / on, 0: open / off).
    Output {
        /// Group number (the profile's `robot.gripper_io`).
        group: u16,
        /// The gripper state it carries.
        gripper: Gripper,
    },
}

impl HsesRequest {
    /// A short name for logs and errors.
    pub fn name(&self) -> &'static str {
        match self {
            HsesRequest::Status => "status (0x72)",
            HsesRequest::Position => "position (0x75)",
            HsesRequest::Alarm => "alarm (0x70)",
            HsesRequest::ResetAlarm => "alarm reset (0x82)",
            HsesRequest::Hold(_) => "hold (0x83)",
            HsesRequest::Servo(_) => "servo (0x83)",
            HsesRequest::MoveBy { .. } => "move (0x8A)",
            HsesRequest::Output { .. } => "I/O write (0x78)",
        }
    }

    /// Command, instance, attribute, service and payload.
    pub fn parts(&self) -> (u16, u16, u8, u8, heapless::Vec<u8, 104>) {
        let mut p = heapless::Vec::new();
        // The largest payload, a move, is 26 words: the 104 bytes of the buffer.
        let word = |p: &mut heapless::Vec<u8, 104>, v: i32| p.extend_from_slice(&v.to_le_bytes()).expect("≤ 26 words");
        let on_off = |on: bool| if on { 1 } else { 2 };
        let head = match *self {
            HsesRequest::Status => (cmd::STATUS, 1, 0, service::GET_ALL),
            HsesRequest::Position => (cmd::POSITION, ROBOT1_CARTESIAN, 0, service::GET_ALL),
            HsesRequest::Alarm => (cmd::ALARM, 1, 0, service::GET_ALL),
            HsesRequest::ResetAlarm => {
                word(&mut p, 1);
                (cmd::RESET, 1, 1, service::SET_SINGLE)
            }
            HsesRequest::Hold(on) => {
                word(&mut p, on_off(on));
                (cmd::HOLD_SERVO, 1, 1, service::SET_SINGLE)
            }
            HsesRequest::Servo(on) => {
                word(&mut p, on_off(on));
                (cmd::HOLD_SERVO, 2, 1, service::SET_SINGLE)
            }
            HsesRequest::MoveBy { dx, dy, dz, speed } => {
                let um = |mm: f32| (mm * 1000.0).round() as i32;
                // robot 1, station 0, speed class 1 (V, 0.1 mm/s), speed, base frame, X Y Z µm,
                // then Rx Ry Rz, two reserved, type, extended type, tool, user frame, 3 base
                // axes and 6 station axes: 26 words in all.
                let head = [1, 0, 1, (speed * 10.0).round() as i32, BASE_FRAME, um(dx), um(dy), um(dz)];
                for v in head.into_iter().chain(std::iter::repeat_n(0, 18)) {
                    word(&mut p, v);
                }
                (cmd::MOVE, MOVE_STRAIGHT_INCREMENTAL, 1, service::SET_ALL)
            }
            HsesRequest::Output { group, gripper } => {
                p.push(u8::from(gripper == Gripper::Closed)).expect("one byte of 104");
                (cmd::IO, group, 1, service::SET_SINGLE)
            }
        };
        (head.0, head.1, head.2, head.3, p)
    }
}

/// A reply as read off the wire.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reply {
    /// The request id it answers.
    pub request_id: u8,
    /// The request's service + 0x80.
    pub service: u8,
    /// 0 when the controller did what was asked.
    pub status: u8,
    /// The added status when `status` is not 0.
    pub added: u16,
    /// The data.
    pub payload: Payload,
}

/// A datagram that is not an HSES reply, or a refusal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum HsesError {
    /// Not a well-formed reply (short, wrong magic, sizes that disagree, not a reply).
    #[error("malformed HSES reply: {0}")]
    Malformed(&'static str),
    /// The controller refused the command.
    #[error("the controller refused {request}: status {status:#04x}, added status {added:#06x} ({})", added_status(*added))]
    Refused {
        /// The request's name.
        request: &'static str,
        /// Reply status.
        status: u8,
        /// Added status.
        added: u16,
    },
}

/// What an added status code means (the Yaskawa manual's table, as the dissector has it).
pub fn added_status(code: u16) -> &'static str {
    match code {
        0x2010 => "manipulator operating",
        0x2050 => "command hold",
        0x2060 => "alarm or error",
        0x2070 => "servo off",
        0x2080 => "incorrect mode",
        0x2100 => "command remote not set",
        0x3010 => "turn the servo on",
        0xB008 => "robot and station both set",
        0xB009 | 0xB00A => "speed error or not set",
        0xB00B => "coordinate error",
        _ => "see the controller's manual",
    }
}

/// The datagram asking `request` under `request_id`.
pub fn encode(request_id: u8, request: &HsesRequest) -> Datagram {
    let (command, instance, attribute, service, payload) = request.parts();
    let mut d = Datagram::new();
    let mut put = |b: &[u8]| d.extend_from_slice(b).expect("a request fits a datagram");
    put(b"YERC");
    put(&(HEADER_LEN as u16).to_le_bytes());
    put(&(payload.len() as u16).to_le_bytes());
    put(&[0x03, 1, 0, request_id]);
    put(&0u32.to_le_bytes());
    put(b"99999999");
    put(&command.to_le_bytes());
    put(&instance.to_le_bytes());
    put(&[attribute, service, 0, 0]);
    put(&payload);
    d
}

/// Reads a reply datagram; any byte string is either a [`Reply`] or an error.
pub fn decode(bytes: &[u8]) -> Result<Reply, HsesError> {
    let bad = HsesError::Malformed;
    if bytes.len() < HEADER_LEN {
        return Err(bad("shorter than the 32-byte header"));
    }
    if &bytes[..4] != b"YERC" || u16::from_le_bytes([bytes[4], bytes[5]]) != HEADER_LEN as u16 {
        return Err(bad("not a YERC header"));
    }
    let size = u16::from_le_bytes([bytes[6], bytes[7]]) as usize;
    if size > MAX_PAYLOAD || bytes.len() != HEADER_LEN + size {
        return Err(bad("data size disagrees with the datagram"));
    }
    if bytes[10] != 1 {
        return Err(bad("not a reply (ACK is 0)"));
    }
    let added = match bytes[26] {
        0 => 0,
        1 | 2 => u16::from_le_bytes([bytes[28], bytes[29]]),
        _ => return Err(bad("added-status size beyond 2 words")),
    };
    Ok(Reply {
        request_id: bytes[11],
        service: bytes[24],
        status: bytes[25],
        added,
        payload: Payload::from_slice(&bytes[HEADER_LEN..]).expect("size checked"),
    })
}

/// The controller's status words, decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Status {
    /// A move is executing.
    pub running: bool,
    /// Teach mode.
    pub teach: bool,
    /// Play mode.
    pub play: bool,
    /// Command remote is set.
    pub remote: bool,
    /// Held (pendant, external or command).
    pub hold: bool,
    /// An alarm is raised.
    pub alarm: bool,
    /// An error is raised.
    pub error: bool,
    /// Servo power is on.
    pub servo: bool,
}

impl Status {
    /// Decodes the two words of a status reply.
    pub fn decode(payload: &[u8]) -> Option<Status> {
        let d1 = u32::from_le_bytes(payload.get(..4)?.try_into().ok()?);
        let d2 = u32::from_le_bytes(payload.get(4..8)?.try_into().ok()?);
        let bit = |w: u32, b: u32| w & (1 << b) != 0;
        Some(Status {
            running: bit(d1, 3),
            teach: bit(d1, 5),
            play: bit(d1, 6),
            remote: bit(d1, 7),
            hold: bit(d2, 1) || bit(d2, 2) || bit(d2, 3),
            alarm: bit(d2, 4),
            error: bit(d2, 5),
            servo: bit(d2, 6),
        })
    }

    /// The two status words this status encodes to.
    pub fn encode(&self) -> [u8; 8] {
        let b = |on: bool, n: u32| u32::from(on) << n;
        let d1 = b(self.running, 3) | b(self.teach, 5) | b(self.play, 6) | b(self.remote, 7);
        let d2 = b(self.hold, 3) | b(self.alarm, 4) | b(self.error, 5) | b(self.servo, 6);
        let mut out = [0; 8];
        out[..4].copy_from_slice(&d1.to_le_bytes());
        out[4..].copy_from_slice(&d2.to_le_bytes());
        out
    }

    /// Why motion is impossible, if it is.
    pub fn not_ready(&self) -> Option<&'static str> {
        if !self.remote {
            Some("command remote is not set (the pendant's REMOTE key)")
        } else if !self.play {
            Some("the controller is not in PLAY mode")
        } else if self.alarm || self.error {
            Some("an alarm or error is raised")
        } else if !self.servo {
            Some("servo power is off")
        } else {
            None
        }
    }
}

/// X, Y, Z in mm of a position reply (13 words; X Y Z in µm at words 5, 6, 7).
pub fn decode_position(payload: &[u8]) -> Option<[f32; 3]> {
    if payload.len() < 13 * 4 {
        return None;
    }
    let word = |i: usize| i32::from_le_bytes(payload[4 * i..4 * i + 4].try_into().expect("4 bytes"));
    Some([word(5) as f32 / 1000.0, word(6) as f32 / 1000.0, word(7) as f32 / 1000.0])
}

/// The alarm code of an alarm reply (its first word).
pub fn decode_alarm(payload: &[u8]) -> Option<u32> {
    Some(u32::from_le_bytes(payload.get(..4)?.try_into().ok()?))
}

impl From<HsesError> for RobotError {
    fn from(e: HsesError) -> Self {
        RobotError::Hses(e)
    }
}
