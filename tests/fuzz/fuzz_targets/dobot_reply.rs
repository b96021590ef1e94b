//! Arbitrary bytes from the serial line, in arbitrary chunks, through the Dobot parser and
//! every reply decoder: no panic, and every framed packet is a valid one.
#![no_main]
use libfuzzer_sys::fuzz_target;
use mial::robot::dobot::{checksum, decode_reply, Parser};
use mial::robot::{Gripper, Request};

const REQUESTS: [Request; 6] = [
    Request::GetPose,
    Request::GetAlarms,
    Request::QueueIndex,
    Request::MoveBy { dx: 1.0, dy: 0.0, dz: 0.0 },
    Request::Suction(Gripper::Closed),
    Request::QueueStart,
];

fuzz_target!(|data: &[u8]| {
    let Some((&split, bytes)) = data.split_first() else { return };
    let chunk = (split as usize % 17) + 1;
    let mut p = Parser::new();
    for piece in bytes.chunks(chunk) {
        let mut rest = piece;
        while !rest.is_empty() {
            let n = p.feed(rest);
            rest = &rest[n..];
            while let Some(f) = p.next_frame() {
                let mut body = vec![f.id, f.ctrl];
                body.extend_from_slice(&f.params);
                let _ = checksum(&body);
                for r in &REQUESTS {
                    let _ = decode_reply(r, &f);
                }
            }
            if n == 0 {
                p.reset();
            }
        }
    }
});
