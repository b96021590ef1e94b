//! `mial run` against a fake Dobot Magician written from Dobot's own SDK, not from mial's
//! encoder: its framing, checksum and command table below are taken from the vendor's
//! sources (wcaarls/dobot, a copy of Dobot's SDK: `dobot_api/src/ProtocolID.h` for the ids,
//! `dobot_api/src/DobotDll.cpp` / `CDobot.cpp` for which commands are written (rw = 1) or
//! queued, `Packet.cpp` for the checksum, `DobotType.h` for the packed parameter structs)
//! and share no code with `mial::robot::dobot`. Every packet mial sends is checked against
//! that table; a packet the vendor does not define gets no answer, as on the real arm.

use std::io::{Read, Write};
use std::path::Path;
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// One command of the vendor's table: id, rw, isQueued (None: either), parameter bytes of
/// the request, parameter bytes of the reply.
struct Rule {
    name: &'static str,
    id: u8,
    rw: bool,
    queued: Option<bool>,
    params: usize,
    reply: usize,
}

/// The commands mial may send, as Dobot's SDK sends them.
const RULES: &[Rule] = &[
    // ProtocolGetPose = 10; reply Pose: x, y, z, r, jointAngle[4] as float (32 bytes).
    Rule { name: "GetPose", id: 10, rw: false, queued: Some(false), params: 0, reply: 32 },
    // ProtocolAlarmsState = 20: GetAlarmsState reads (rw 0), ClearAllAlarmsState writes (rw 1).
    Rule { name: "GetAlarmsState", id: 20, rw: false, queued: Some(false), params: 0, reply: ALARM_BYTES },
    Rule { name: "ClearAllAlarmsState", id: 20, rw: true, queued: Some(false), params: 0, reply: 0 },
    // ProtocolEndEffectorSuctionCup = 62, ProtocolEndEffectorGripper = 63: isCtrlEnabled, isSucked/isGripped.
    Rule { name: "SetEndEffectorSuctionCup", id: 62, rw: true, queued: None, params: 2, reply: 0 },
    Rule { name: "SetEndEffectorGripper", id: 63, rw: true, queued: None, params: 2, reply: 0 },
    // ProtocolPTPCmd = 84: PTPCmd {ptpMode u8; x, y, z, r float} = 17 bytes, queued.
    Rule { name: "SetPTPCmd", id: 84, rw: true, queued: Some(true), params: 17, reply: 0 },
    // ProtocolFunctionQueuedCmdBase = 240: StartExec +0, StopExec +1, ForceStopExec +2, Clear +5.
    Rule { name: "SetQueuedCmdStartExec", id: 240, rw: true, queued: Some(false), params: 0, reply: 0 },
    Rule { name: "SetQueuedCmdStopExec", id: 241, rw: true, queued: Some(false), params: 0, reply: 0 },
    Rule { name: "SetQueuedCmdForceStopExec", id: 242, rw: true, queued: Some(false), params: 0, reply: 0 },
    Rule { name: "SetQueuedCmdClear", id: 245, rw: true, queued: Some(false), params: 0, reply: 0 },
    // ProtocolQueuedCmdCurrentIndex = 246: reply uint64.
    Rule { name: "GetQueuedCmdCurrentIndex", id: 246, rw: false, queued: Some(false), params: 0, reply: 8 },
];

/// Alarm bytes this fake reports (current firmware: 32; the SDK takes the reply's length).
const ALARM_BYTES: usize = 32;

/// Dobot's checksum (`Packet.cpp`): the two's complement of the byte sum of the payload.
fn vendor_checksum(payload: &[u8]) -> u8 {
    let sum: u32 = payload.iter().map(|&b| u32::from(b)).sum();
    ((256 - sum % 256) % 256) as u8
}

fn packet(id: u8, ctrl: u8, params: &[u8]) -> Vec<u8> {
    let mut payload = vec![id, ctrl];
    payload.extend_from_slice(params);
    let mut p = vec![0xAA, 0xAA, payload.len() as u8];
    p.extend_from_slice(&payload);
    p.push(vendor_checksum(&payload));
    p
}

/// What the fake saw, in order.
#[derive(Debug, Default)]
struct Seen {
    /// Names of the valid commands, in order.
    commands: Vec<&'static str>,
    /// Anything that is not a valid packet of the vendor's table.
    violations: Vec<String>,
    /// Motions (PTP mode 7, MOVL_INC) received after an alarm was raised.
    motions_after_alarm: usize,
    /// Every MOVL_INC delta.
    moves: Vec<[f32; 3]>,
}

/// The fake's state and behaviour.
struct Fake {
    pose: [f32; 3],
    index: u64,
    alarm: [u8; ALARM_BYTES],
    /// Raise alarm bit (byte 20, bit 3) when this many motions have arrived.
    alarm_after_moves: Option<usize>,
    /// The alarm cannot be cleared (a limit switch held).
    sticky: bool,
    seen: Arc<Mutex<Seen>>,
}

impl Fake {
    fn handle(&mut self, id: u8, ctrl: u8, params: &[u8]) -> Option<Vec<u8>> {
        let (rw, queued) = (ctrl & 1 == 1, ctrl & 2 == 2);
        let mut seen = self.seen.lock().unwrap();
        let Some(rule) = RULES.iter().find(|r| r.id == id && r.rw == rw) else {
            seen.violations.push(format!("id {id} with rw={rw} is not a command Dobot defines"));
            return None;
        };
        if rule.queued.is_some_and(|q| q != queued) || params.len() != rule.params {
            seen.violations.push(format!(
                "{}: ctrl {ctrl:#04x} with {} parameter bytes (the SDK sends isQueued={:?}, {} bytes)",
                rule.name,
                params.len(),
                rule.queued,
                rule.params
            ));
            return None;
        }
        seen.commands.push(rule.name);
        let alarmed = self.alarm.iter().any(|&b| b != 0);
        let reply: Vec<u8> = match (id, rw) {
            (10, _) => {
                let mut p = Vec::new();
                for v in [self.pose[0], self.pose[1], self.pose[2], 0.0, 0.0, 0.0, 0.0, 0.0] {
                    p.extend_from_slice(&v.to_le_bytes());
                }
                p
            }
            (20, false) => self.alarm.to_vec(),
            (20, true) => {
                if !self.sticky {
                    self.alarm = [0; ALARM_BYTES];
                }
                Vec::new()
            }
            (84, _) => {
                if params[0] != 7 {
                    seen.violations.push(format!("SetPTPCmd mode {} (mial uses 7, MOVL_INC)", params[0]));
                }
                let f = |i: usize| f32::from_le_bytes(params[1 + 4 * i..5 + 4 * i].try_into().unwrap());
                let d = [f(0), f(1), f(2)];
                if alarmed {
                    seen.motions_after_alarm += 1;
                } else {
                    (0..3).for_each(|k| self.pose[k] += d[k]);
                }
                seen.moves.push(d);
                if self.alarm_after_moves == Some(seen.moves.len()) {
                    self.alarm[20] |= 1 << 3;
                }
                Vec::new()
            }
            (246, _) => self.index.to_le_bytes().to_vec(),
            _ => Vec::new(),
        };
        let reply = if queued {
            self.index += 1;
            self.index.to_le_bytes().to_vec()
        } else {
            reply
        };
        debug_assert!(queued || reply.len() == rule.reply);
        Some(packet(id, ctrl, &reply))
    }
}

/// Serves the fake on `master` until `stop`; strict framing: a byte that does not start a
/// valid packet is a violation.
fn serve(mut master: serialport::TTYPort, mut fake: Fake, stop: Arc<AtomicBool>) {
    serialport::SerialPort::set_timeout(&mut master, Duration::from_millis(20)).unwrap();
    let mut buf: Vec<u8> = Vec::new();
    let mut chunk = [0u8; 256];
    while !stop.load(Ordering::Acquire) {
        match master.read(&mut chunk) {
            Ok(0) => break,
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => continue,
            Err(_) => break,
        }
        loop {
            if buf.len() < 3 {
                break;
            }
            if buf[0] != 0xAA || buf[1] != 0xAA {
                fake.seen.lock().unwrap().violations.push(format!("garbage byte {:#04x}", buf[0]));
                buf.remove(0);
                continue;
            }
            let len = buf[2] as usize;
            if buf.len() < 3 + len + 1 {
                break;
            }
            let payload = buf[3..3 + len].to_vec();
            let sum = buf[3 + len];
            buf.drain(..4 + len);
            if len < 2 || vendor_checksum(&payload) != sum {
                fake.seen.lock().unwrap().violations.push(format!("bad packet {payload:02x?} checksum {sum:#04x}"));
                continue;
            }
            if let Some(reply) = fake.handle(payload[0], payload[1], &payload[2..]) {
                master.write_all(&reply).unwrap();
            }
        }
    }
}

/// Runs `mial run` for `ticks` ticks on a copy of firmware-config/dobot-magician.toml whose
/// port is a pseudo-terminal served by `fake`, with recorded frames; returns the output.
fn run_against(fake: Fake, ticks: u32) -> std::process::Output {
    let (master, slave) = serialport::TTYPort::pair().unwrap();
    let port = serialport::SerialPort::name(&slave).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let frames = root.join("tests/fixtures/frames");
    let bundle = root.join("models/paper-score-120");
    let text = std::fs::read_to_string(root.join("firmware-config/dobot-magician.toml"))
        .unwrap()
        .replacen("\"/dev/ttyUSB0\"", &format!("{port:?}"), 1)
        // Room for a loaded test machine: a late reply would end the run (the profile's 50 ms
        // is for a real arm on a controller that runs nothing else).
        .replacen("reply_timeout_ms = 50", "reply_timeout_ms = 150", 1)
        // And a deadline a loaded machine meets: this test is about the wire, not the 5 Hz.
        .replacen("rate_hz = 5.0", "rate_hz = 1.0", 1)
        .replacen("\"../models/paper-score-120\"", &format!("{:?}", bundle.display().to_string()), 1)
        .replacen("source = \"v4l2\"", &format!("source = \"recorded\"\npath = {:?}", frames.display().to_string()), 1);
    let dir = tempfile::tempdir().unwrap();
    let profile = dir.path().join("magician.toml");
    std::fs::write(&profile, text).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let server = {
        let stop = stop.clone();
        std::thread::spawn(move || serve(master, fake, stop))
    };
    let out = Command::new(env!("CARGO_BIN_EXE_mial"))
        .args(["run", "--json", "--ticks", &ticks.to_string(), "--config"])
        .arg(&profile)
        .output()
        .unwrap();
    stop.store(true, Ordering::Release);
    server.join().unwrap();
    drop(slave);
    out
}

fn fake(alarm_after_moves: Option<usize>, sticky: bool, standing: bool) -> (Fake, Arc<Mutex<Seen>>) {
    let seen = Arc::new(Mutex::new(Seen::default()));
    let mut alarm = [0; ALARM_BYTES];
    if standing {
        alarm[20] = 1 << 3;
    }
    let f = Fake { pose: [220.0, 0.0, 60.0], index: 0, alarm, alarm_after_moves, sticky, seen: seen.clone() };
    (f, seen)
}

#[test]
fn mial_starts_moves_and_stops_a_fake_magician_built_from_the_vendor_sdk() {
    // A standing alarm (byte 20, past the first 16) that clears when asked, as after a reset.
    let (f, seen) = fake(None, false, true);
    let out = run_against(f, 12);
    let seen = seen.lock().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(seen.violations.is_empty(), "{:?}", seen.violations);
    let first_move = seen.commands.iter().position(|c| *c == "SetPTPCmd").expect("mial moved the arm");
    let clear = seen.commands.iter().position(|c| *c == "ClearAllAlarmsState").expect("alarms were cleared");
    assert!(clear < first_move, "{:?}", seen.commands);
    // The end of the run: force-stop, clear the queue, open the suction cup (on_stop = open).
    let tail: Vec<_> = seen.commands.iter().rev().take(4).rev().copied().collect();
    assert_eq!(
        tail,
        ["SetQueuedCmdForceStopExec", "SetQueuedCmdClear", "SetQueuedCmdStartExec", "SetEndEffectorSuctionCup"]
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["motions"].as_u64().unwrap() as usize, seen.moves.len(), "{report}");
    assert!(seen.moves.iter().all(|d| d.iter().all(|v| v.abs() <= 10.0)), "{:?}", seen.moves);
}

#[test]
fn an_alarm_past_byte_16_raised_mid_run_stops_mial_before_another_motion() {
    let (f, seen) = fake(Some(2), true, false);
    let out = run_against(f, 30);
    let seen = seen.lock().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "an alarm must end the run with an error");
    assert!(stderr.contains("0xa3"), "names the alarm (byte 20 bit 3 = id 0xa3): {stderr}");
    assert!(seen.violations.is_empty(), "{:?}", seen.violations);
    assert_eq!(seen.moves.len(), 2, "{:?}", seen.commands);
    assert_eq!(seen.motions_after_alarm, 0);
}

#[test]
fn an_alarm_that_does_not_clear_keeps_the_arm_from_starting() {
    let (f, seen) = fake(None, true, true);
    let out = run_against(f, 10);
    let seen = seen.lock().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("0xa3"));
    assert!(seen.moves.is_empty(), "{:?}", seen.commands);
    assert!(seen.violations.is_empty(), "{:?}", seen.violations);
}

#[test]
fn every_request_mial_can_send_is_a_command_of_the_vendors_table() {
    use mial::robot::{Gripper, Request};
    let requests = [
        Request::GetPose,
        Request::GetAlarms,
        Request::ClearAlarms,
        Request::MoveBy { dx: 10.0, dy: -10.0, dz: 2.5 },
        Request::Gripper(Gripper::Closed),
        Request::Suction(Gripper::Open),
        Request::QueueStart,
        Request::QueueStop,
        Request::QueueForceStop,
        Request::QueueClear,
        Request::QueueIndex,
    ];
    for req in requests {
        let bytes = mial::robot::dobot::encode(&req);
        assert_eq!(&bytes[..2], &[0xAA, 0xAA], "{req:?}");
        let len = bytes[2] as usize;
        assert_eq!(bytes.len(), 3 + len + 1, "{req:?}: length byte counts id, ctrl and params");
        let payload = &bytes[3..3 + len];
        assert_eq!(vendor_checksum(payload), bytes[3 + len], "{req:?}: checksum");
        let (id, ctrl, params) = (payload[0], payload[1], &payload[2..]);
        let (rw, queued) = (ctrl & 1 == 1, ctrl & 2 == 2);
        assert_eq!(ctrl & !3, 0, "{req:?}: only rw and isQueued bits");
        let rule =
            RULES.iter().find(|r| r.id == id && r.rw == rw).unwrap_or_else(|| panic!("{req:?}: id {id} rw {rw}"));
        assert!(rule.queued.is_none_or(|q| q == queued), "{req:?} as {}: isQueued {queued}", rule.name);
        assert_eq!(params.len(), rule.params, "{req:?} as {}", rule.name);
    }
}
