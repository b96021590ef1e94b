//! Arbitrary bytes from a line-protocol bridge through the line parser: no panic.
#![no_main]
use libfuzzer_sys::fuzz_target;
use mial::robot::line::LineProtocol;
use mial::robot::{Gripper, Protocol, Request};

fuzz_target!(|data: &[u8]| {
    let requests = [Request::GetPose, Request::GetAlarms, Request::QueueIndex, Request::Gripper(Gripper::Open)];
    let mut p = LineProtocol::default();
    let mut i = 0;
    let mut rest = data;
    while !rest.is_empty() {
        let n = p.feed(rest);
        rest = &rest[n..];
        while let Some(r) = p.next_reply(&requests[i % requests.len()]) {
            let _ = r;
            i += 1;
        }
        if n == 0 {
            p.reset();
        }
    }
});
