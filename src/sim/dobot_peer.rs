//! The far end of the serial link in simulation: answers the Dobot binary protocol the way
//! a Magician does, and applies motions to the [`World`](super::World).
//!
//! Queued commands (moves, end effector) run when the queue is started; each gets the next
//! queue index, and the reply to GetQueuedCmdCurrentIndex is the last one executed. A move
//! completes at once (the kinematics are instantaneous), within the arm's reach.

use std::io::{self, Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use super::SharedWorld;
use crate::robot::dobot::{frame, id, Frame, Parser, PTP_MOVL_INC};
use crate::robot::{Gripper, Port};
use crate::safety::Limits;

/// A running simulated Dobot.
#[derive(Debug)]
pub struct DobotPeer {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<io::Result<PeerStats>>>,
}

/// What the peer saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PeerStats {
    /// Requests answered.
    pub requests: u64,
    /// Bytes skipped while resynchronising on garbage.
    pub skipped: u64,
    /// Moves whose target lay outside the workspace box the peer was told to watch.
    pub outside_box: u64,
}

struct Queue {
    running: bool,
    next_index: u64,
    executed: u64,
    pending: Vec<Frame>,
    limits: Option<Limits>,
    outside_box: u64,
}

impl DobotPeer {
    /// Serves `port` from a thread until [`DobotPeer::stop`].
    pub fn spawn(port: Box<dyn Port>, world: SharedWorld) -> DobotPeer {
        DobotPeer::spawn_watching(port, world, None)
    }

    /// Like [`DobotPeer::spawn`], also counting every move whose target leaves `limits`
    /// (an independent check of the runtime's safety box, made where the bytes arrive).
    pub fn spawn_watching(mut port: Box<dyn Port>, world: SharedWorld, limits: Option<Limits>) -> DobotPeer {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("sim-dobot".into())
            .spawn(move || {
                port.set_read_timeout(Duration::from_millis(20))?;
                let mut parser = Parser::new();
                let mut queue =
                    Queue { running: false, next_index: 1, executed: 0, pending: Vec::new(), limits, outside_box: 0 };
                let mut stats = PeerStats::default();
                let mut buf = [0u8; 256];
                while !flag.load(Ordering::Acquire) {
                    let n = match port.read(&mut buf) {
                        Ok(0) => break,
                        Ok(n) => n,
                        Err(e) if matches!(e.kind(), io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock) => continue,
                        Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                        // The runtime closed its end.
                        Err(_) => break,
                    };
                    let mut rest = &buf[..n];
                    while !rest.is_empty() {
                        let took = parser.feed(rest);
                        rest = &rest[took..];
                        while let Some(request) = parser.next_frame() {
                            let reply = answer(&request, &world, &mut queue);
                            port.write_all(&reply)?;
                            stats.requests += 1;
                        }
                    }
                    stats.skipped = parser.skipped;
                    stats.outside_box = queue.outside_box;
                }
                Ok(stats)
            })
            .expect("spawning a thread");
        DobotPeer { stop, thread: Some(thread) }
    }

    /// Stops serving and returns what the peer saw.
    pub fn stop(mut self) -> io::Result<PeerStats> {
        self.stop.store(true, Ordering::Release);
        self.thread.take().expect("joined once").join().unwrap_or_else(|_| Err(io::Error::other("sim peer panicked")))
    }
}

impl Drop for DobotPeer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
    }
}

fn run_queued(cmd: &Frame, world: &SharedWorld, limits: Option<&Limits>, outside: &mut u64) {
    let mut w = world.lock().expect("world lock");
    match cmd.id {
        id::SET_PTP_CMD if cmd.params.first() == Some(&PTP_MOVL_INC) && cmd.params.len() >= 17 => {
            let f = |i: usize| f32::from_le_bytes(cmd.params[1 + 4 * i..5 + 4 * i].try_into().expect("4 bytes"));
            let target = [w.tip[0] + f(0), w.tip[1] + f(1), w.tip[2] + f(2)];
            if limits.is_some_and(|l| !l.contains(target)) {
                *outside += 1;
            }
            w.move_by([f(0), f(1), f(2)]);
        }
        id::END_EFFECTOR_SUCTION_CUP | id::END_EFFECTOR_GRIPPER if cmd.params.len() >= 2 => {
            let on = cmd.params[0] != 0 && cmd.params[1] != 0;
            w.set_gripper(if on { Gripper::Closed } else { Gripper::Open });
        }
        _ => {}
    }
}

fn drain(queue: &mut Queue, world: &SharedWorld) {
    if queue.running {
        for cmd in queue.pending.drain(..) {
            run_queued(&cmd, world, queue.limits.as_ref(), &mut queue.outside_box);
            queue.executed += 1;
        }
    }
}

/// The reply packet to one request.
fn answer(req: &Frame, world: &SharedWorld, queue: &mut Queue) -> crate::robot::dobot::Packet {
    let ack = |params: &[u8]| frame(req.id, req.ctrl, params);
    if req.is_queued() {
        let index = queue.next_index;
        queue.next_index += 1;
        queue.pending.push(req.clone());
        drain(queue, world);
        return ack(&index.to_le_bytes());
    }
    match req.id {
        id::GET_POSE => {
            let w = world.lock().expect("world lock");
            let [x, y, z] = w.tip;
            let j1 = y.atan2(x).to_degrees();
            let mut p = [0u8; 32];
            for (i, v) in [x, y, z, 0.0, j1, 0.0, 0.0, 0.0].into_iter().enumerate() {
                p[4 * i..4 * i + 4].copy_from_slice(&v.to_le_bytes());
            }
            ack(&p)
        }
        id::GET_ALARMS_STATE => ack(&world.lock().expect("world lock").alarms.to_le_bytes()),
        id::CLEAR_ALL_ALARMS_STATE => {
            world.lock().expect("world lock").alarms = 0;
            ack(&[])
        }
        id::QUEUED_CMD_START_EXEC => {
            queue.running = true;
            drain(queue, world);
            ack(&[])
        }
        id::QUEUED_CMD_STOP_EXEC | id::QUEUED_CMD_FORCE_STOP_EXEC => {
            queue.running = false;
            ack(&[])
        }
        id::QUEUED_CMD_CLEAR => {
            queue.executed += queue.pending.len() as u64;
            queue.pending.clear();
            ack(&[])
        }
        id::GET_QUEUED_CMD_CURRENT_INDEX => ack(&queue.executed.to_le_bytes()),
        // Unknown ids are echoed back empty, as the firmware does for commands it ignores.
        _ => ack(&[]),
    }
}
