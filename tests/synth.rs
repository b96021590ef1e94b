//! The scene renderer, checked from the rendered pixels (not from its own placement list).

use mial::synth::{Renderer, SceneSpec, Split};

const SIZE: usize = 64;

fn renderer() -> Renderer {
    Renderer::new(SceneSpec::default())
}

/// Apple pixels: the red apple is the only sprite with R > 150, G < 90, B < 90.
fn is_apple_red(p: &[u8]) -> bool {
    p[0] > 150 && p[1] < 90 && p[2] < 90
}

/// Centroids of 4-connected red blobs, found independently of the renderer.
fn apple_blobs(rgb: &[u8]) -> Vec<(f32, f32)> {
    let mut seen = vec![false; SIZE * SIZE];
    let mut blobs = Vec::new();
    for start in 0..SIZE * SIZE {
        if seen[start] || !is_apple_red(&rgb[start * 3..]) {
            continue;
        }
        let (mut stack, mut sx, mut sy, mut n) = (vec![start], 0.0, 0.0, 0.0);
        seen[start] = true;
        while let Some(p) = stack.pop() {
            let (x, y) = (p % SIZE, p / SIZE);
            sx += x as f32 + 0.5;
            sy += y as f32 + 0.5;
            n += 1.0;
            let neighbours = [(x.wrapping_sub(1), y), (x + 1, y), (x, y.wrapping_sub(1)), (x, y + 1)];
            for (nx, ny) in neighbours {
                if nx < SIZE && ny < SIZE {
                    let q = ny * SIZE + nx;
                    if !seen[q] && is_apple_red(&rgb[q * 3..]) {
                        seen[q] = true;
                        stack.push(q);
                    }
                }
            }
        }
        if n > 20.0 {
            blobs.push((sx / n, sy / n));
        }
    }
    blobs
}

#[test]
fn scenes_are_deterministic_and_independent_of_how_many_are_drawn() {
    let r = renderer();
    let a = r.scene(Split::Test, 5, 17, None);
    let b = r.scene(Split::Test, 5, 17, None);
    assert_eq!(a.rgb, b.rgb);
    assert_eq!(a.label, b.label);
    assert_ne!(a.rgb, r.scene(Split::Test, 6, 17, None).rgb);
    assert_ne!(a.rgb, r.scene(Split::Test, 5, 18, None).rgb);
}

#[test]
fn training_scenes_never_touch_the_bottom_right_quadrant_and_test_scenes_do() {
    let r = renderer();
    let touches = |rgb: &[u8]| {
        (SIZE / 2..SIZE).any(|y| (SIZE / 2..SIZE).any(|x| rgb[(y * SIZE + x) * 3..][..3] != [255, 255, 255]))
    };
    for i in 0..300 {
        assert!(!touches(&r.scene(Split::Train, 1, i, None).rgb), "train scene {i}");
    }
    let test_hits = (0..300).filter(|i| touches(&r.scene(Split::Test, 1, *i, None).rgb)).count();
    assert!(test_hits > 100, "only {test_hits} of 300 test scenes use the bottom-right quadrant");
}

#[test]
fn apple_counts_follow_the_split() {
    let r = renderer();
    let count = |split, i| apple_blobs(&r.scene(split, 3, i, None).rgb).len();
    let train: Vec<usize> = (0..200).map(|i| count(Split::Train, i)).collect();
    let test: Vec<usize> = (0..200).map(|i| count(Split::Test, i)).collect();
    assert!(train.iter().all(|n| (1..=2).contains(n)) && train.contains(&1) && train.contains(&2));
    assert!(test.iter().all(|n| (1..=3).contains(n)) && test.contains(&3));
    assert!((0..50).all(|i| apple_blobs(&r.scene(Split::Test, 3, i, Some(3)).rgb).len() == 3));
}

#[test]
fn the_label_is_the_first_apple_in_raster_order_of_feature_map_cells() {
    let r = renderer();
    let cell = SIZE as f32 / SceneSpec::default().grid as f32;
    let mut checked = 0;
    for i in 0..400 {
        let scene = r.scene(Split::Test, 11, i, None);
        let mut blobs = apple_blobs(&scene.rgb);
        // A blob centroid is within 2 px of its sprite's centre; keep only scenes whose first
        // apple is first whatever that error, so the check cannot depend on it.
        let span = |v: f32| (((v - 2.0) / cell).floor() as i64, ((v + 2.0) / cell).floor() as i64);
        blobs.sort_by(|a, b| (a.1, a.0).partial_cmp(&(b.1, b.0)).unwrap());
        let first_for_sure = |a: &(f32, f32), b: &(f32, f32)| {
            let ((ar0, ar1), (br0, br1)) = (span(a.1), span(b.1));
            let ((_, ac1), (bc0, _)) = (span(a.0), span(b.0));
            ar1 < br0 || (ar0 == ar1 && br0 == br1 && ar0 == br0 && ac1 < bc0)
        };
        let Some(first) = blobs.iter().find(|a| blobs.iter().all(|b| std::ptr::eq(*a, b) || first_for_sure(a, b)))
        else {
            continue;
        };
        let (fx, fy) = *first;
        // The red part of the sprite sits about 1 px below its centre (stem and leaf on top);
        // apples never overlap, so 2 px still tells them apart.
        assert!(
            (fx - scene.label[0]).abs() < 2.0 && (fy - scene.label[1]).abs() < 2.0,
            "scene {i}: label {:?}, first blob ({fx}, {fy}) of {blobs:?}",
            scene.label
        );
        checked += 1;
    }
    assert!(checked > 150, "only {checked} scenes checked");
}

#[test]
fn synth_command_writes_the_data_contract() {
    let tmp = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mial"))
        .args(["synth", "localization", "--split", "train", "--n", "10", "--seed", "4", "--out"])
        .arg(tmp.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let read = |f: &str| std::fs::read(tmp.path().join(f)).unwrap();
    let image_bytes = read("images.npy");
    let images = npyz::NpyFile::new(&image_bytes[..]).unwrap();
    assert_eq!(images.shape(), &[10, 64, 64, 3]);
    let pixels: Vec<u8> = images.into_vec().unwrap();
    let labels: Vec<f32> = npyz::NpyFile::new(&read("labels.npy")[..]).unwrap().into_vec().unwrap();
    let scene = renderer().scene(Split::Train, 4, 7, None);
    assert_eq!(&pixels[7 * 64 * 64 * 3..8 * 64 * 64 * 3], &scene.rgb[..]);
    assert_eq!(&labels[14..16], &scene.label);
    let meta: serde_json::Value = serde_json::from_slice(&read("meta.json")).unwrap();
    assert_eq!((meta["split"].as_str(), meta["seed"].as_u64(), meta["n"].as_u64()), (Some("train"), Some(4), Some(10)));
    // objects.npy: scene 7's sprites as placed (centres), unused rows -1, the label one of its apples.
    let object_bytes = read("objects.npy");
    let objects = npyz::NpyFile::new(&object_bytes[..]).unwrap();
    assert_eq!(objects.shape(), &[10, 5, 3]);
    let rows: Vec<f32> = objects.into_vec().unwrap();
    let mine = &rows[7 * 15..8 * 15];
    for (k, row) in mine.chunks_exact(3).enumerate() {
        match scene.objects.get(k) {
            Some(o) => assert_eq!(row, &[o.kind as f32, o.x as f32 + 6.0, o.y as f32 + 6.0], "object {k}"),
            None => assert_eq!(row, &[-1.0, -1.0, -1.0], "unused row {k}"),
        }
    }
    assert!(mine.chunks_exact(3).any(|r| r[0] == 0.0 && r[1..] == scene.label), "label is no apple's centre");
    assert_eq!(meta["kinds"][0].as_str(), Some("apple"));
    assert_eq!(meta["kinds"].as_array().map(Vec::len), Some(6));
}
