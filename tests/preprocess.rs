//! Preprocessing against the trainer's (numpy) preprocessing, and the resize rule.

use mial::bundle::{Bundle, ChannelOrder, Resize};
use mial::golden::load_cases;
use mial::preprocess::Preprocess;

fn spec_and_cases() -> (mial::bundle::InputSpec, Vec<mial::golden::GoldenCase>) {
    let dir = crate::util::model("parity-score");
    let b = Bundle::open(&dir).unwrap();
    (b.manifest.input.clone(), load_cases(&dir, &b.manifest).unwrap())
}

#[test]
fn matches_the_trainers_preprocessing() {
    let (spec, cases) = spec_and_cases();
    let pre = Preprocess::new(&spec);
    for case in &cases {
        let mut x = vec![0.0; case.x.len()];
        pre.run(&case.rgb, case.width, case.height, &mut x).unwrap();
        let worst = x.iter().zip(&case.x).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
        assert!(worst < 1e-6, "{worst}");
    }
}

#[test]
fn nearest_resize_undoes_an_integer_upscale() {
    let (mut spec, cases) = spec_and_cases();
    spec.resize = Resize::Nearest;
    let pre = Preprocess::new(&spec);
    let case = &cases[0];
    let (w, h) = (case.width, case.height);
    let big: Vec<u8> = (0..h * 3)
        .flat_map(|y| (0..w * 3).flat_map(move |x| [y / 3, x / 3]))
        .flat_map(|yx| [yx])
        .collect::<Vec<_>>()
        .chunks(2)
        .flat_map(|yx| case.rgb[(yx[0] * w + yx[1]) * 3..][..3].to_vec())
        .collect();
    let mut x = vec![0.0; case.x.len()];
    pre.run(&big, w * 3, h * 3, &mut x).unwrap();
    let worst = x.iter().zip(&case.x).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
    assert!(worst < 1e-6, "{worst}");
}

#[test]
fn a_frame_of_another_size_is_refused_without_a_resize_rule() {
    let (spec, _) = spec_and_cases();
    let pre = Preprocess::new(&spec);
    let mut x = vec![0.0; 3 * spec.width * spec.height];
    let err = pre.run(&vec![0; 10 * 10 * 3], 10, 10, &mut x).unwrap_err();
    assert_eq!((err.got_width, err.got_height, err.width, err.height), (10, 10, 48, 32));
    let err = pre.run(&[0; 5], 48, 32, &mut x).unwrap_err();
    assert_eq!(err.got_width, 48);
}

#[test]
fn bgr_models_get_their_channels_swapped() {
    let (mut spec, cases) = spec_and_cases();
    spec.channel_order = ChannelOrder::Bgr;
    let pre = Preprocess::new(&spec);
    let case = &cases[0];
    let plane = case.width * case.height;
    let mut x = vec![0.0; case.x.len()];
    pre.run(&case.rgb, case.width, case.height, &mut x).unwrap();
    // mean and std are equal per channel in this bundle, so BGR is RGB with planes swapped.
    let worst = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(p, q)| (p - q).abs()).fold(0.0, f32::max);
    assert!(worst(&x[..plane], &case.x[2 * plane..]) < 1e-6);
    assert!(worst(&x[2 * plane..], &case.x[..plane]) < 1e-6);
    assert!(worst(&x[..plane], &case.x[..plane]) > 1e-2, "the planes must really differ for this to test anything");
}

#[test]
fn a_crop_cuts_the_models_view_out_of_a_larger_frame() {
    let (mut spec, cases) = spec_and_cases();
    let case = &cases[0];
    let (w, h) = (case.width, case.height);
    // The golden image pasted at (5, 7) into a 64×50 frame of noise.
    let (fw, fh) = (64, 50);
    let mut rng = fastrand::Rng::with_seed(3);
    let mut frame: Vec<u8> = (0..fw * fh * 3).map(|_| rng.u8(..)).collect();
    for y in 0..h {
        frame[((y + 7) * fw + 5) * 3..][..w * 3].copy_from_slice(&case.rgb[y * w * 3..][..w * 3]);
    }
    spec.crop = Some([5, 7, w, h]);
    let pre = Preprocess::new(&spec);
    let mut x = vec![0.0; case.x.len()];
    pre.run(&frame, fw, fh, &mut x).unwrap();
    let worst = x.iter().zip(&case.x).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
    assert!(worst < 1e-6, "against PyTorch's x of the uncropped image: {worst}");
    // A crop reaching past the frame is refused, and the error says so.
    spec.crop = Some([40, 7, w, h]);
    let e = Preprocess::new(&spec).run(&frame, fw, fh, &mut x).unwrap_err().to_string();
    assert!(e.contains("crop") && e.contains("64×50"), "{e}");
}
