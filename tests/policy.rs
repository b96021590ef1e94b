//! The autoregressive policy: eq. (1) call by call, greedy and seeded sampling.

use mial::bundle::Bundle;
use mial::engine::Engine;
use mial::golden::load_cases;
use mial::localize::Kernel;
use mial::policy::{Logits, Policy, Sampling};

fn policy(sampling: Sampling) -> (Policy, Vec<mial::golden::GoldenCase>) {
    let dir = crate::util::model("parity-score");
    let mut bundle = Bundle::open(&dir).unwrap();
    let cases = load_cases(&dir, &bundle.manifest).unwrap();
    let graph = bundle.policy.take().unwrap();
    (Policy::new(graph, &bundle.manifest.heads, 4, sampling), cases)
}

fn run(p: &mut Policy, case: &mial::golden::GoldenCase) -> Vec<usize> {
    let mut logits = Logits::new();
    let f = [case.f[0], case.f[1]];
    p.act(f, case.state.as_ref().unwrap(), &mut logits).unwrap().iter().map(|a| a.index).collect()
}

#[test]
fn greedy_feeds_back_each_sampled_action_like_pytorch() {
    // The golden logits of head i were computed by PyTorch with heads < i fed back; a
    // policy that fed back nothing (or everything at once) would differ from head 1 on.
    let (mut p, cases) = policy(Sampling::Greedy);
    for case in &cases {
        let mut logits = Logits::new();
        let actions = p.act([case.f[0], case.f[1]], case.state.as_ref().unwrap(), &mut logits).unwrap();
        let want = case.logits.as_ref().unwrap();
        assert_eq!(logits.len(), want.len());
        for (a, b) in logits.iter().zip(want) {
            assert!((a - b).abs() < 1e-4, "{a} vs {b}");
        }
        let got: Vec<i64> = actions.iter().map(|a| a.index as i64).collect();
        assert_eq!(&got, case.actions.as_ref().unwrap());
        for a in &actions {
            let total: f32 = a.probs[..a.classes].iter().sum();
            assert!((total - 1.0).abs() < 1e-5);
        }
    }
}

#[test]
fn same_seed_same_actions_and_other_seeds_differ() {
    let draws = |seed| {
        let (mut p, cases) = policy(Sampling::temperature(5.0, seed));
        (0..40).flat_map(|i| run(&mut p, &cases[i % cases.len()])).collect::<Vec<_>>()
    };
    assert_eq!(draws(42), draws(42));
    assert_ne!(draws(42), draws(43), "a hot temperature over 160 draws should not repeat another seed exactly");
}

#[test]
fn a_hot_temperature_visits_classes_greedy_never_picks() {
    let (mut greedy, cases) = policy(Sampling::Greedy);
    let (mut hot, _) = policy(Sampling::temperature(50.0, 1));
    let g = run(&mut greedy, &cases[0]);
    let differs = (0..50).any(|_| run(&mut hot, &cases[0]) != g);
    assert!(differs);
}

#[test]
fn state_of_the_wrong_length_is_refused() {
    let (mut p, _) = policy(Sampling::Greedy);
    let mut logits = Logits::new();
    let err = p.act([0.5, 0.5], &[1.0, 2.0], &mut logits).unwrap_err();
    assert!(err.to_string().contains("state has 2 values"), "{err}");
}

#[test]
fn engine_step_is_deterministic_under_a_seed() {
    let dir = crate::util::model("parity-score");
    let cases = load_cases(&dir, &Bundle::open(&dir).unwrap().manifest).unwrap();
    let actions = |seed| {
        let mut e =
            Engine::new(Bundle::open(&dir).unwrap(), Kernel::detect().unwrap(), Sampling::temperature(2.0, seed));
        (0..12)
            .map(|i| {
                let c = &cases[i % cases.len()];
                let out = e.step(&c.rgb, c.width, c.height, c.state.as_ref().unwrap()).unwrap();
                out.actions.iter().map(|a| a.value).collect::<Vec<_>>()
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(actions(9), actions(9));
}
