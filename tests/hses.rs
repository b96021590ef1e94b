//! The MotoMini's HSES wire: requests and replies compared byte for byte with an independent
//! implementation (the `moto-hses-proto` crate) where it covers a command, the move payload
//! with the field table of Yaskawa's manual (as its Wireshark dissector has it), and the
//! arm's behaviour against the simulated YRC1000micro on a 127.0.0.1 UDP socket.

use std::time::Duration;

use mial::robot::hses::{self, HsesRequest, Status};
use mial::robot::motomini::{MotoMini, UdpLink};
use mial::robot::{ArmDriver, Gripper, RobotError};
use mial::safety::Limits;
use mial::sim::yrc_peer::{WhileRunning, YrcPeer};
use mial::sim::World;
use moto_hses_proto::{
    AlarmAttribute, AlarmReset, Command, HoldServoControl, HsesRequestMessage, HsesResponseMessage, ReadAlarmData,
    ReadStatus,
};
use proptest::prelude::*;

/// moto-hses-proto's bytes for `c` under request id `id` (division 1, robot control).
fn theirs<C: Command>(id: u8, c: &C) -> Vec<u8> {
    let m = HsesRequestMessage::new(
        1,
        0,
        id,
        C::command_id(),
        c.instance(),
        c.attribute(),
        c.service(),
        c.serialize().unwrap(),
    )
    .unwrap();
    m.encode().to_vec()
}

#[test]
fn hses_requests_match_moto_hses_proto_byte_for_byte() {
    let id = 0x5A;
    let cases: Vec<(HsesRequest, Vec<u8>)> = vec![
        (HsesRequest::Status, theirs(id, &ReadStatus::new())),
        (HsesRequest::Alarm, theirs(id, &ReadAlarmData::new(1, AlarmAttribute::All))),
        (
            HsesRequest::ResetAlarm,
            theirs(id, &AlarmReset::new(moto_hses_proto::commands::alarm::AlarmResetType::Reset)),
        ),
        (HsesRequest::Hold(true), theirs(id, &HoldServoControl::hold_on())),
        (HsesRequest::Hold(false), theirs(id, &HoldServoControl::hold_off())),
        (HsesRequest::Servo(true), theirs(id, &HoldServoControl::servo_on())),
        (HsesRequest::Servo(false), theirs(id, &HoldServoControl::servo_off())),
    ];
    for (req, want) in cases {
        assert_eq!(hses::encode(id, &req).as_slice(), want.as_slice(), "{req:?}");
    }
}

#[test]
fn hses_replies_written_by_moto_hses_proto_decode_to_the_same_fields() {
    let status_words = Status { running: true, play: true, remote: true, servo: true, ..Status::default() }.encode();
    let ok = HsesResponseMessage::new(1, 1, 7, 0x01, 0, 0, status_words.to_vec()).unwrap().encode();
    let r = hses::decode(&ok).unwrap();
    assert_eq!((r.request_id, r.service, r.status, r.added), (7, 0x81, 0, 0));
    // Their status decoder reads our status words the same way.
    let st = moto_hses_proto::Status::from_bytes(&r.payload).unwrap();
    let ours = Status::decode(&r.payload).unwrap();
    assert_eq!(
        (st.data1.running, st.data1.play, st.data1.remote, st.data2.servo_on, st.data2.alarm),
        (ours.running, ours.play, ours.remote, ours.servo, ours.alarm)
    );
    let refused = HsesResponseMessage::new(1, 1, 9, 0x02, 0x1F, 0x2010, Vec::new()).unwrap().encode();
    let r = hses::decode(&refused).unwrap();
    assert_eq!((r.request_id, r.status, r.added), (9, 0x1F, 0x2010));
    assert_eq!(hses::added_status(r.added), "manipulator operating");
}

#[test]
fn the_move_request_follows_the_field_table() {
    // Built from the manual's table, word by word (offsets in bytes), not from the encoder.
    let mut want = Vec::new();
    want.extend_from_slice(b"YERC"); // 0: identifier
    want.extend_from_slice(&[0x20, 0x00]); // 4: header size 32
    want.extend_from_slice(&[0x68, 0x00]); // 6: data size 104
    want.extend_from_slice(&[0x03, 0x01, 0x00, 0x11]); // 8: reserved 3, division 1, ack 0, request id
    want.extend_from_slice(&[0, 0, 0, 0]); // 12: block number 0
    want.extend_from_slice(b"99999999"); // 16: reserved
    want.extend_from_slice(&[0x8A, 0x00, 0x03, 0x00, 0x01, 0x02, 0x00, 0x00]); // 24: cmd, instance 3, attr 1, service 2
    let words: [i32; 26] = {
        let mut w = [0; 26];
        w[0] = 1; // 0: robot 1
        w[2] = 1; // 8: speed class 1 = V (mm/s)
        w[3] = 1000; // 12: 100.0 mm/s in 0.1 mm/s
        w[4] = 16; // 16: base frame
        w[5] = 10_000; // 20: X +10 mm in µm
        w[6] = -2_500; // 24: Y −2.5 mm
        w[7] = 1; // 28: Z +0.001 mm
        w
    };
    for v in words {
        want.extend_from_slice(&v.to_le_bytes());
    }
    let got = hses::encode(0x11, &HsesRequest::MoveBy { dx: 10.0, dy: -2.5, dz: 0.001, speed: 100.0 });
    assert_eq!(got.as_slice(), want.as_slice());
}

proptest! {
    #[test]
    fn any_datagram_is_a_reply_or_an_error(bytes in prop::collection::vec(any::<u8>(), 0..600)) {
        let _ = hses::decode(&bytes);
    }

    #[test]
    fn a_valid_header_with_any_payload_decodes(id: u8, status: u8, added: u16, payload in prop::collection::vec(any::<u8>(), 0..479)) {
        let m = HsesResponseMessage::new(1, 1, id, 0x01, status, added, payload.clone()).unwrap().encode();
        let r = hses::decode(&m).unwrap();
        prop_assert_eq!(r.request_id, id);
        prop_assert_eq!(r.status, status);
        prop_assert_eq!(r.payload.as_slice(), payload.as_slice());
    }
}

fn limits() -> Limits {
    Limits { min: [150.0, -75.0, 5.0], max: [290.0, 75.0, 120.0], step_mm: [10.0, 10.0, 10.0], reach_mm: 320.0 }
}

fn motomini(timeout_ms: u64) -> (MotoMini, YrcPeer) {
    let world = World::new([220.0, 0.0, 60.0], Vec::new()).shared();
    let peer = YrcPeer::spawn(world, Some(limits())).unwrap();
    let link = UdpLink::connect(peer.addr(), Duration::from_millis(timeout_ms)).unwrap();
    (MotoMini::new(link, 10010), peer)
}

#[test]
fn a_lost_move_reply_is_never_sent_again() {
    let (mut arm, peer) = motomini(150);
    arm.start(Gripper::Open).unwrap();
    arm.state().unwrap();
    let c = peer.controller();
    c.lock().unwrap().faults.lose = true;
    // The move arrives and runs; only its reply is lost.
    assert!(matches!(
        arm.step([10.0, 0.0, 0.0], Gripper::Open, None).unwrap(),
        mial::robot::arm::StepSent::Sent { moved: true }
    ));
    assert_eq!(arm.lost_move_replies, 1);
    c.lock().unwrap().faults.lose = false;
    // While it may still run, no second move is sent.
    std::thread::sleep(Duration::from_millis(200));
    let s = arm.state().unwrap();
    assert_eq!(s.plan_from, [230.0, 0.0, 60.0], "planned from where the lost move ends");
    let stats = peer.stop().unwrap();
    assert_eq!(stats.moves, 1);
}

#[test]
fn stale_duplicated_and_truncated_replies_are_skipped_and_another_id_times_out() {
    let (mut arm, peer) = motomini(150);
    arm.start(Gripper::Open).unwrap();
    let c = peer.controller();
    c.lock().unwrap().faults.duplicate = true;
    for _ in 0..3 {
        arm.state().unwrap();
    }
    assert!(arm.link().stale_replies >= 2, "the duplicates were recognised as stale");
    c.lock().unwrap().faults = Default::default();
    c.lock().unwrap().faults.truncate = true;
    assert!(matches!(arm.state(), Err(RobotError::Timeout { .. })));
    assert!(arm.link().malformed >= 1);
    c.lock().unwrap().faults = Default::default();
    c.lock().unwrap().faults.wrong_id = true;
    let e = arm.state().unwrap_err();
    assert!(e.is_link_fault(), "{e}");
    c.lock().unwrap().faults = Default::default();
    arm.state().unwrap();
    peer.stop().unwrap();
}

#[test]
fn a_move_goes_only_to_an_idle_controller_whatever_it_does_with_one_sent_while_running() {
    for mode in [WhileRunning::Refuse, WhileRunning::Queue] {
        let (mut arm, peer) = motomini(150);
        peer.controller().lock().unwrap().while_running = mode;
        arm.start(Gripper::Open).unwrap();
        let l = limits();
        for _ in 0..40 {
            let s = arm.state().unwrap();
            let delta = l.plan(s.plan_from, [1, 1, 1]).unwrap();
            arm.step(delta, Gripper::Open, None).unwrap();
            std::thread::sleep(Duration::from_millis(15));
        }
        let stats = peer.stop().unwrap();
        assert_eq!(stats.refused_while_running, 0, "{mode:?}");
        assert_eq!(stats.outside_box, 0, "{mode:?}");
        assert!(stats.moves > 3, "{mode:?}: {stats:?}");
    }
}

#[test]
fn a_controller_out_of_remote_or_with_the_servo_gone_does_not_move() {
    let (mut arm, peer) = motomini(150);
    let c = peer.controller();
    c.lock().unwrap().remote = false;
    let e = arm.start(Gripper::Open).unwrap_err();
    assert!(matches!(e, RobotError::NotReady { .. }) && e.to_string().contains("REMOTE"), "{e}");
    c.lock().unwrap().remote = true;
    arm.start(Gripper::Open).unwrap();
    c.lock().unwrap().servo = false;
    let e = arm.state().unwrap_err();
    assert!(e.to_string().contains("servo"), "{e}");
    c.lock().unwrap().alarm = Some(4414);
    let e = arm.state().unwrap_err();
    assert!(matches!(e, RobotError::ControllerAlarm { code: 4414 }), "{e}");
    let stats = peer.stop().unwrap();
    assert_eq!(stats.moves, 0);
}

#[test]
fn mial_run_drives_the_simulated_motomini_through_the_loop_inside_the_box() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("firmware-config/motomini-sim.toml"))
        .unwrap()
        .replacen(
            "\"../models/paper-score-120\"",
            &format!("{:?}", root.join("models/paper-score-120").display().to_string()),
            1,
        )
        // Room for a loaded test machine (a reply later than the timeout ends the run): the
        // test is about the protocol, not the rate, so the wire runs at 1 Hz with a timeout a
        // busy debug build cannot miss (the fast clock skips the idle time between ticks).
        .replacen("reply_timeout_ms = 50", "reply_timeout_ms = 800", 1)
        .replacen("rate_hz = 5.0", "rate_hz = 1.0", 1);
    let dir = tempfile::tempdir().unwrap();
    let profile = dir.path().join("motomini-sim.toml");
    std::fs::write(&profile, text).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mial"))
        .args(["run", "--fast", "--ticks", "60", "--json", "--config"])
        .arg(&profile)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["sim"]["outside_box"], 0, "{r}");
    assert_eq!(r["errors"], 0, "{r}");
    assert!(r["motions"].as_u64().unwrap() >= 1, "{r}");
    assert_eq!(r["motions"], r["sim"]["moves"], "every motion mial counted reached the controller: {r}");
}
