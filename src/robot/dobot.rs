//! The Dobot Magician's binary serial protocol (115200 8N1), as the vendor's
//! *Dobot Magician Communication Protocol* describes it:
//!
//! ```text
//! AA AA | len | id | ctrl | params (len − 2 bytes, little-endian) | checksum
//! ```
//! `len` counts id, ctrl and params; `ctrl` bit 0 is rw (1 = write/set), bit 1 is isQueued;
//! the checksum is the two's complement of the byte sum of id, ctrl and params, so that
//! id + ctrl + params + checksum ≡ 0 (mod 256). Requests and replies share the framing; a
//! queued command's reply carries the queue index (u64) it was given.
//!
//! Encoding writes into a fixed-capacity [`Packet`]; [`Parser`] frames replies out of a byte
//! stream, resynchronising on garbage, bad checksums and partial packets, without allocating.

use super::{Alarms, Gripper, Pose, ProtocolError, Reply, Request};

/// Most parameter bytes a packet may carry (GetPose replies carry 32, alarms 16 or 32).
pub const MAX_PARAMS: usize = 64;
/// A whole packet: header, length, id, ctrl, params, checksum.
pub type Packet = heapless::Vec<u8, { MAX_PARAMS + 6 }>;

/// Command ids used by mial (vendor protocol, section "Command list").
pub mod id {
    /// Current Cartesian pose and joint angles (8 × f32).
    pub const GET_POSE: u8 = 10;
    /// Alarms: read with rw = 0 (GetAlarmsState, a bitmap of as many bytes as the firmware
    /// sends), cleared with rw = 1 (ClearAllAlarmsState). The vendor has no separate clear id
    /// (`ProtocolID.h`: `ProtocolAlarmsState = ProtocolFunctionALARMBase + 0`, nothing at 21).
    pub const ALARMS_STATE: u8 = 20;
    /// Suction cup: (isCtrlEnabled u8, isSucked u8).
    pub const END_EFFECTOR_SUCTION_CUP: u8 = 62;
    /// Gripper: (isCtrlEnabled u8, isGripped u8).
    pub const END_EFFECTOR_GRIPPER: u8 = 63;
    /// Point-to-point move: (ptpMode u8, x, y, z, r f32).
    pub const SET_PTP_CMD: u8 = 84;
    /// Start executing the command queue.
    pub const QUEUED_CMD_START_EXEC: u8 = 240;
    /// Stop executing the command queue (after the current command).
    pub const QUEUED_CMD_STOP_EXEC: u8 = 241;
    /// Stop executing the command queue now.
    pub const QUEUED_CMD_FORCE_STOP_EXEC: u8 = 242;
    /// Drop every queued command.
    pub const QUEUED_CMD_CLEAR: u8 = 245;
    /// Index of the command the queue is executing (u64).
    pub const GET_QUEUED_CMD_CURRENT_INDEX: u8 = 246;
}

/// PTP mode 7, MOVL_INC: a linear move by (x, y, z, r) relative to the current pose.
pub const PTP_MOVL_INC: u8 = 7;

const CTRL_WRITE: u8 = 0x01;
const CTRL_QUEUED: u8 = 0x02;

/// The checksum byte for id, ctrl and params.
pub fn checksum(body: &[u8]) -> u8 {
    body.iter().fold(0u8, |s, &b| s.wrapping_add(b)).wrapping_neg()
}

/// Frames one packet `id`, `ctrl`, `params`.
pub fn frame(id: u8, ctrl: u8, params: &[u8]) -> Packet {
    assert!(params.len() <= MAX_PARAMS, "params fit a packet by construction");
    let mut p = Packet::new();
    // Header 5 + params ≤ MAX_PARAMS + checksum 1: a Packet's capacity, by the assert above.
    p.extend_from_slice(&[0xAA, 0xAA, params.len() as u8 + 2, id, ctrl]).expect("5 header bytes");
    p.extend_from_slice(params).expect("params ≤ MAX_PARAMS");
    let sum = checksum(&p[3..]);
    p.push(sum).expect("the checksum's byte is counted in Packet");
    p
}

/// The packet that asks for `request`.
pub fn encode(request: &Request) -> Packet {
    let mut params = heapless::Vec::<u8, MAX_PARAMS>::new();
    let (id, ctrl) = match *request {
        Request::GetPose => (id::GET_POSE, 0),
        Request::GetAlarms => (id::ALARMS_STATE, 0),
        Request::ClearAlarms => (id::ALARMS_STATE, CTRL_WRITE),
        Request::MoveBy { dx, dy, dz } => {
            // Mode byte + four f32: 17 of MAX_PARAMS bytes.
            params.push(PTP_MOVL_INC).expect("17 bytes fit MAX_PARAMS");
            for v in [dx, dy, dz, 0.0] {
                params.extend_from_slice(&v.to_le_bytes()).expect("17 bytes fit MAX_PARAMS");
            }
            (id::SET_PTP_CMD, CTRL_WRITE | CTRL_QUEUED)
        }
        Request::Gripper(g) | Request::Suction(g) => {
            params.extend_from_slice(&[1, (g == Gripper::Closed) as u8]).expect("2 bytes fit MAX_PARAMS");
            let id = if matches!(request, Request::Gripper(_)) {
                id::END_EFFECTOR_GRIPPER
            } else {
                id::END_EFFECTOR_SUCTION_CUP
            };
            (id, CTRL_WRITE | CTRL_QUEUED)
        }
        Request::QueueStart => (id::QUEUED_CMD_START_EXEC, CTRL_WRITE),
        Request::QueueStop => (id::QUEUED_CMD_STOP_EXEC, CTRL_WRITE),
        Request::QueueForceStop => (id::QUEUED_CMD_FORCE_STOP_EXEC, CTRL_WRITE),
        Request::QueueClear => (id::QUEUED_CMD_CLEAR, CTRL_WRITE),
        Request::QueueIndex => (id::GET_QUEUED_CMD_CURRENT_INDEX, 0),
    };
    frame(id, ctrl, &params)
}

/// A message as the parser hands it out (a capture frame is `capture::Frame`; this is a packet).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Message {
    /// Command id.
    pub id: u8,
    /// Control byte (rw, isQueued).
    pub ctrl: u8,
    /// Parameter bytes.
    pub params: heapless::Vec<u8, MAX_PARAMS>,
}

impl Message {
    /// Whether the queued bit is set.
    pub fn is_queued(&self) -> bool {
        self.ctrl & CTRL_QUEUED != 0
    }

    /// Whether the write bit is set.
    pub fn is_write(&self) -> bool {
        self.ctrl & CTRL_WRITE != 0
    }

    fn f32_at(&self, i: usize) -> Option<f32> {
        Some(f32::from_le_bytes(self.params.get(4 * i..4 * i + 4)?.try_into().ok()?))
    }

    fn u64_at0(&self) -> Option<u64> {
        Some(u64::from_le_bytes(self.params.get(..8)?.try_into().ok()?))
    }
}

/// Interprets a reply frame to `request`.
pub fn decode_reply(request: &Request, frame: &Message) -> Result<Reply, ProtocolError> {
    let expected = encode(request)[3];
    if frame.id != expected {
        return Err(ProtocolError::UnexpectedReply { expected, got: frame.id });
    }
    let short = ProtocolError::ShortReply { id: frame.id, got: frame.params.len() };
    match request {
        Request::GetPose => {
            let v = |i| frame.f32_at(i).ok_or(short);
            Ok(Reply::Pose(Pose { x: v(0)?, y: v(1)?, z: v(2)?, gripper: None }))
        }
        // Read and clear share id 20; an empty write ack is a late reply to a clear.
        Request::GetAlarms if frame.params.is_empty() && frame.is_write() => {
            Err(ProtocolError::UnexpectedReply { expected, got: frame.id })
        }
        Request::GetAlarms if frame.params.is_empty() => Err(short),
        Request::GetAlarms => Ok(Reply::Alarms(Alarms::from_bytes(&frame.params))),
        Request::QueueIndex => Ok(Reply::QueueIndex(frame.u64_at0().ok_or(short)?)),
        Request::MoveBy { .. } | Request::Gripper(_) | Request::Suction(_) => {
            Ok(Reply::Queued(frame.u64_at0().ok_or(short)?))
        }
        _ => Ok(Reply::Done),
    }
}

/// Frames packets out of a byte stream. Garbage before a header, a length that cannot be a
/// packet, and a bad checksum each drop one byte and resume the search, so one corrupted
/// byte costs at most the packet it hit.
#[derive(Debug, Default)]
pub struct Parser {
    buf: heapless::Vec<u8, 256>,
    /// Bytes thrown away while resynchronising.
    pub skipped: u64,
}

impl Parser {
    /// An empty parser.
    pub fn new() -> Parser {
        Parser::default()
    }

    /// Appends received bytes; returns how many were taken (the rest must be fed again
    /// after [`Parser::next_frame`] has drained what is buffered).
    pub fn feed(&mut self, bytes: &[u8]) -> usize {
        let room = self.buf.capacity() - self.buf.len();
        let n = room.min(bytes.len());
        self.buf.extend_from_slice(&bytes[..n]).expect("n ≤ the room left");
        n
    }

    /// Discards everything buffered (after a timeout: a half packet will never complete).
    pub fn reset(&mut self) {
        self.skipped += self.buf.len() as u64;
        self.buf.clear();
    }

    /// The next complete, valid packet, if one is buffered.
    pub fn next_frame(&mut self) -> Option<Message> {
        loop {
            let start = self.buf.windows(2).position(|w| w == [0xAA, 0xAA]);
            let Some(start) = start else {
                // Keep a trailing 0xAA: it may be the first half of a header.
                let keep = usize::from(self.buf.last() == Some(&0xAA));
                self.drop_front(self.buf.len() - keep);
                return None;
            };
            self.drop_front(start);
            if self.buf.len() < 3 {
                return None;
            }
            let len = self.buf[2] as usize;
            if !(2..=MAX_PARAMS + 2).contains(&len) {
                self.drop_front(1);
                continue;
            }
            if self.buf.len() < 3 + len + 1 {
                return None;
            }
            let body = &self.buf[3..3 + len];
            if checksum(body) != self.buf[3 + len] {
                self.drop_front(1);
                continue;
            }
            let frame = Message {
                id: body[0],
                ctrl: body[1],
                params: heapless::Vec::from_slice(&body[2..]).expect("len ≤ MAX_PARAMS + 2"),
            };
            let used = 4 + len;
            self.buf.copy_within(used.., 0);
            self.buf.truncate(self.buf.len() - used);
            return Some(frame);
        }
    }

    fn drop_front(&mut self, n: usize) {
        self.skipped += n as u64;
        self.buf.copy_within(n.., 0);
        self.buf.truncate(self.buf.len() - n);
    }
}
