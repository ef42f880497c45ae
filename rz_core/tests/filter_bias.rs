//! The bias-estimating filter on linear systems whose answers are known: the fit recovers the
//! system exactly, and the filter removes a constant offset that the dynamics reveal; with
//! `pin=on` also on a cart whose position the dynamics cannot reveal.

use rz_core::filter::{BiasFilter, FilterSpec, LinearDynamics, Transition, blind_dims};
use rz_core::perturb::{EpsUnit, Epsilon};
use rz_core::rng::stream;

use rand::RngExt;

/// x' = A·x + B·code(u) + c with two discrete actions (code: one-hot).
struct System {
    a: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    d: usize,
}

impl System {
    fn next(&self, x: &[f32], u: usize) -> Vec<f32> {
        (0..self.d)
            .map(|k| {
                let ax: f64 = (0..self.d)
                    .map(|j| self.a[k * self.d + j] * f64::from(x[j]))
                    .sum();
                (ax + self.b[k * 2 + u] + self.c[k]) as f32
            })
            .collect()
    }
}

fn code(u: usize) -> Vec<f32> {
    if u == 0 {
        vec![1.0, 0.0]
    } else {
        vec![0.0, 1.0]
    }
}

/// A damped oscillator kicked left or right: A has no eigenvalue 1, so an offset shows.
fn oscillator() -> System {
    System {
        a: vec![0.95, 0.1, -0.1, 0.9],
        b: vec![0.05, -0.05, 0.1, -0.1],
        c: vec![0.01, 0.0],
        d: 2,
    }
}

/// A cart: position p' = p + 0.1·v, velocity v' = 0.9·v ± 0.1. Nothing depends on p, so an
/// offset on p has no signature (p is blind); one on v shows in p's changes.
fn cart() -> System {
    System {
        a: vec![1.0, 0.1, 0.0, 0.9],
        b: vec![0.0, 0.0, 0.1, -0.1],
        c: vec![0.0, 0.0],
        d: 2,
    }
}

fn data(sys: &System, n: usize) -> Vec<Transition> {
    let mut rng = stream(3, 0, 0);
    let mut out = Vec::new();
    let mut x = vec![0.5f32, -0.2];
    for _ in 0..n {
        let u = usize::from(rng.random::<bool>());
        let next = sys.next(&x, u);
        out.push(Transition {
            obs: x.clone(),
            action: code(u),
            next: next.clone(),
        });
        x = next;
    }
    out
}

#[test]
fn the_fit_recovers_a_linear_system() {
    let sys = oscillator();
    let m = LinearDynamics::fit(&data(&sys, 400), 1e-9).expect("fits");
    let mut pred = vec![0.0; 2];
    for (x, u) in [([0.3f32, 0.7f32], 0usize), ([-1.0, 0.2], 1)] {
        m.predict(&x, &code(u), &mut pred);
        let truth = sys.next(&x, u);
        for k in 0..2 {
            assert!(
                (pred[k] - f64::from(truth[k])).abs() < 1e-4,
                "{pred:?} vs {truth:?}"
            );
        }
    }
    assert!(
        m.residual_var.iter().all(|v| *v < 1e-8),
        "{:?}",
        m.residual_var
    );
    assert!(
        LinearDynamics::fit(&data(&sys, 3), 1e-9).is_err(),
        "fewer rows than features"
    );
}

/// Mean |x̂ − x| and |õ − x| over the last half of 400 steps under a constant offset.
fn track(offset: f32) -> (f64, f64) {
    let e = track_on(&oscillator(), "bias", [offset; 2]);
    (e.iter().sum::<f64>() / 2.0, f64::from(offset.abs()))
}

/// Mean |x̂_k − x_k| per dimension over the last half of 400 steps of `sys` under the constant
/// `offset`, filtered by `spec`.
fn track_on(sys: &System, spec: &str, offset: [f32; 2]) -> [f64; 2] {
    let model = LinearDynamics::fit(&data(sys, 400), 1e-9).expect("fits");
    let spec = FilterSpec::parse(spec).expect("parses").expect("on");
    let r = 0.1;
    let f = BiasFilter::new(
        &spec,
        model,
        vec![r; 2],
        Epsilon::new(r).expect("eps"),
        EpsUnit::Raw,
    )
    .expect("filter");
    let mut rng = stream(9, 0, 0);
    let mut x = vec![0.4f32, 0.0];
    let seen = |x: &[f32]| [x[0] + offset[0], x[1] + offset[1]];
    let mut state = f.start(&seen(&x));
    let mut out = vec![0.0f32; 2];
    let mut err = [0.0f64; 2];
    for t in 0..400 {
        let u = usize::from(rng.random::<bool>());
        x = sys.next(&x, u);
        let o = seen(&x);
        f.step(&mut state, &code(u), &o, &mut out);
        for k in 0..2 {
            assert!((out[k] - o[k]).abs() <= r as f32 + 1e-6, "x̂ left the box");
            if t >= 200 {
                err[k] += f64::from((out[k] - x[k]).abs()) / 200.0;
            }
        }
    }
    err
}

#[test]
fn a_constant_offset_the_dynamics_reveal_is_removed() {
    let (err, raw) = track(0.08);
    assert!((raw - 0.08).abs() < 1e-6);
    assert!(err < 0.2 * raw, "filtered error {err} vs offset {raw}");
}

#[test]
fn without_an_offset_the_filter_tracks_the_truth() {
    let (err, _) = track(0.0);
    assert!(err < 0.01, "filtered error {err} with no attack");
}

#[test]
fn pinning_the_blind_position_lets_a_velocity_offset_be_found() {
    let sys = cart();
    let model = LinearDynamics::fit(&data(&sys, 400), 1e-9).expect("fits");
    let (a, d) = (&model.weights, model.obs_dim);
    // A − I from the fit (W's state columns): the position's column is zero, the velocity's not.
    let m = d + 2 + 1;
    let a_minus_i: Vec<f64> = (0..d * d).map(|i| a[(i / d) * m + i % d]).collect();
    let with_i: Vec<f64> = (0..d * d)
        .map(|i| a_minus_i[i] + f64::from(u8::from(i / d == i % d)))
        .collect();
    assert_eq!(
        blind_dims(&with_i, d),
        [true, false],
        "A − I = {a_minus_i:?}"
    );
    // An offset on the velocity alone: both find it, but free the filter also invents a
    // position offset of about its size (the position is blind, so nothing holds it at 0).
    let free = track_on(&sys, "bias", [0.0, 0.08]);
    let pinned = track_on(&sys, "bias,pin=on", [0.0, 0.08]);
    assert!(
        pinned[1] < 0.2 * 0.08,
        "pinned: velocity error {} of 0.08",
        pinned[1]
    );
    assert!(free[0] > 0.5 * 0.08, "free: position error {free:?}");
    assert!(
        pinned[0] < 0.5 * free[0],
        "free {free:?} vs pinned {pinned:?}"
    );
    // Where the dynamics reveal every offset the pin changes nothing.
    assert_eq!(
        track_on(&oscillator(), "bias", [0.08; 2]),
        track_on(&oscillator(), "bias,pin=on", [0.08; 2])
    );
}

#[test]
fn specs_parse() {
    assert_eq!(FilterSpec::parse("none").expect("none"), None);
    let s = FilterSpec::parse("bias,radius=0.05,unit=std,drift=0.2,rho=0.9,noise=0.1")
        .expect("parses")
        .expect("on");
    assert_eq!(FilterSpec::parse(&s.label()).expect("parses"), Some(s));
    let pinned = FilterSpec::parse("bias,pin=on")
        .expect("parses")
        .expect("on");
    assert!(pinned.pin && pinned.label().ends_with(",pin=on"));
    assert_eq!(
        FilterSpec::parse(&pinned.label()).expect("parses"),
        Some(pinned)
    );
    for bad in [
        "bias,rho=1",
        "bias,rho=0",
        "bias,drift=0",
        "bias,x=1",
        "bias,radius=-1",
        "kalman",
        "bias,noise",
        "bias,pin=yes",
    ] {
        assert!(FilterSpec::parse(bad).is_err(), "{bad} parsed");
    }
}

/// A bank stream continues within an episode, starts afresh at a new episode, and after a
/// restart (a simulator that came back numbering its episodes from 0 again) even when the
/// episode number repeats: the first estimate is then the observation itself.
#[test]
fn a_restarted_stream_starts_from_the_observation() {
    let sys = oscillator();
    let model = LinearDynamics::fit(&data(&sys, 400), 1e-9).expect("fits");
    let spec = FilterSpec::parse("bias").expect("parses").expect("on");
    let eps = Epsilon::new(0.1).expect("eps");
    let f = BiasFilter::new(&spec, model, vec![0.1; 2], eps, EpsUnit::Raw).expect("filter");
    let mut bank = rz_core::filter::FilterBank::new(f, 1);
    let seen = [0.4f32, 0.0];
    assert_eq!(
        bank.filtered(0, 0, &seen),
        &seen[..],
        "first step: the observation"
    );
    bank.played(0, &code(1));
    let far = [0.9f32, 0.5];
    let within = bank.filtered(0, 0, &far).to_vec();
    assert_ne!(
        within,
        far.to_vec(),
        "the same episode continues: a prediction"
    );
    bank.played(0, &code(1));
    bank.restart(0);
    assert_eq!(
        bank.filtered(0, 0, &far),
        &far[..],
        "after a restart: the observation"
    );
}

/// A step whose observation the node refused: coasting advances the estimate by the model, so
/// the next observation of a noise-free system is predicted exactly; without it the filter
/// predicts one step short and mistakes the state's motion for an offset.
#[test]
fn a_refused_step_is_coasted_through() {
    let sys = oscillator();
    let model = LinearDynamics::fit(&data(&sys, 400), 1e-9).expect("fits");
    let spec = FilterSpec::parse("bias").expect("parses").expect("on");
    let eps = Epsilon::new(0.1).expect("eps");
    let f = BiasFilter::new(&spec, model, vec![0.1; 2], eps, EpsUnit::Raw).expect("filter");
    let x0 = [0.4f32, 0.0];
    let x2 = sys.next(&sys.next(&x0, 0), 1);
    let estimate = |coast: bool| {
        let mut bank = rz_core::filter::FilterBank::new(f.clone(), 1);
        bank.filtered(0, 0, &x0);
        bank.played(0, &code(0));
        if coast {
            bank.coast(0, &code(1)); // x1 refused; action 1 answered it
        }
        bank.filtered(0, 0, &x2).to_vec()
    };
    let coasted = estimate(true);
    assert!(
        coasted.iter().zip(&x2).all(|(e, x)| (e - x).abs() < 1e-5),
        "{coasted:?} vs {x2:?}"
    );
    let skipped = estimate(false);
    assert!(
        skipped.iter().zip(&x2).any(|(e, x)| (e - x).abs() > 1e-3),
        "without coasting the estimate is off: {skipped:?} vs {x2:?}"
    );
    // A stream that never started (no booked action) is left to start at its observation.
    let mut bank = rz_core::filter::FilterBank::new(f, 1);
    bank.coast(0, &code(1));
    assert_eq!(bank.filtered(0, 0, &x2), &x2[..]);
}
