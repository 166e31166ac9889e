//! The physics against independent answers: the reference vectors of a
//! separate implementation, energy conservation, the seed's reported bands,
//! step-size convergence, divergence handling and lane identity.

use forcesweep::control::Gains;
use forcesweep::metrics::Metric;
use forcesweep::model::Scenario;
use forcesweep::model::dynamics::{Body, solve_symmetric};
use forcesweep::model::kinematics::{Pose, ik};
use forcesweep::sim::RunStatus;
use forcesweep::sim::{
    Reference, RunInput, SimdPath, rk4, simulate, simulate_batch, simulate_batch_on, simulate_scenario,
};
use serde_json::Value;

use crate::common::{close, rng};

fn arr(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

#[test]
fn matches_the_reference_vectors_of_an_independent_implementation() {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/reference_vectors.json")).unwrap();
    let doc: Value = serde_json::from_str(&text).unwrap();
    let mut checked = 0;
    for set in doc["sets"].as_array().unwrap() {
        let p = &set["params"];
        let f = |k: &str| p[k].as_f64().unwrap();
        let body = Body { a3: f("a3"), m2: f("m2"), m3: f("m3"), g: f("g"), b: [f("b1"), f("b2"), f("b3")] };
        for st in set["states"].as_array().unwrap() {
            let (q, qd) = (arr(&st["q"]), arr(&st["qd"]));
            let q = [q[0], q[1], q[2]];
            let qd = [qd[0], qd[1], qd[2]];
            let pose = Pose::new(&q);
            let check = |name: &str, got: &[f64], want: Vec<f64>| {
                assert_eq!(got.len(), want.len());
                for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                    assert!((g - w).abs() < 1e-9, "{name}[{i}]: {g} vs {w} at q = {q:?}");
                }
            };
            check("fk", &pose.fk(body.a3, q[0] + q[2]), arr(&st["fk"]));
            check("elbow", &pose.elbow(), arr(&st["elbow"]));
            check("J", pose.jacobian(body.a3).as_flattened(), arr(&st["J"]));
            check("Jdot", pose.jacobian_dot(body.a3, &qd).as_flattened(), arr(&st["Jdot"]));
            check("D", body.mass_matrix(&pose).as_flattened(), arr(&st["D"]));
            check("C", &body.coriolis(&pose, &qd), arr(&st["C"]));
            check("G", &body.gravity(&pose), arr(&st["G"]));
            check("energy", &[body.energy(&pose, &qd)], vec![st["energy"].as_f64().unwrap()]);
            let b = body.damping(&qd);
            let c = body.coriolis(&pose, &qd);
            let g = body.gravity(&pose);
            let rhs = [b[0] - c[0] - g[0], b[1] - c[1] - g[1], b[2] - c[2] - g[2]];
            check("qdd_free", &solve_symmetric(&body.mass_matrix(&pose), &rhs), arr(&st["qdd_free"]));
            let fk = arr(&st["fk"]);
            check("ik_of_fk", &ik(&[fk[0], fk[1], fk[2]], body.a3), arr(&st["ik_of_fk"]));
            checked += 1;
        }
    }
    assert_eq!(checked, 100);
}

/// Relative energy drift over 2 s of the unforced, undamped arm.
fn energy_drift(body: &Body<f64>, h: f64) -> f64 {
    let f = |x: &[f64; 6]| {
        let pose = Pose::new(&[x[0], x[1], x[2]]);
        let qd = [x[3], x[4], x[5]];
        let c = body.coriolis(&pose, &qd);
        let g = body.gravity(&pose);
        let a = solve_symmetric(&body.mass_matrix(&pose), &[-c[0] - g[0], -c[1] - g[1], -c[2] - g[2]]);
        ([x[3], x[4], x[5], a[0], a[1], a[2]], ())
    };
    let energy = |x: &[f64; 6]| body.energy(&Pose::new(&[x[0], x[1], x[2]]), &[x[3], x[4], x[5]]);
    let mut x = [0.4, 0.9, -0.7, 1.2, 0.3, -2.0];
    let e0 = energy(&x);
    let mut worst: f64 = 0.0;
    for _ in 0..(2.0 / h).round() as usize {
        x = rk4::step(&x, h, f(&x), f).0;
        worst = worst.max((energy(&x) - e0).abs());
    }
    worst / e0.abs()
}

#[test]
fn energy_is_conserved_without_control_damping_or_wall() {
    for body in [
        Body { a3: 1.0, m2: 1.0, m3: 1.0, g: 9.81, b: [0.0; 3] },
        Body { a3: 0.7, m2: 1.3, m3: 0.8, g: 9.81, b: [0.0; 3] },
    ] {
        let drift = energy_drift(&body, 1e-4);
        assert!(drift < 1e-8, "relative energy drift {drift:e}");
        // And the drift shrinks like h⁴ (a wrong C would leave a floor).
        let (coarse, half) = (energy_drift(&body, 4e-3), energy_drift(&body, 2e-3));
        assert!(coarse / half > 10.0, "drift {coarse:e} at 4 ms vs {half:e} at 2 ms");
    }
}

#[test]
fn damping_only_removes_energy() {
    let body = Body { a3: 1.0, m2: 1.0, m3: 1.0, g: 9.81, b: [0.5; 3] };
    let f = |x: &[f64; 6]| {
        let pose = Pose::new(&[x[0], x[1], x[2]]);
        let qd = [x[3], x[4], x[5]];
        let (c, g, b) = (body.coriolis(&pose, &qd), body.gravity(&pose), body.damping(&qd));
        let a =
            solve_symmetric(&body.mass_matrix(&pose), &[b[0] - c[0] - g[0], b[1] - c[1] - g[1], b[2] - c[2] - g[2]]);
        ([x[3], x[4], x[5], a[0], a[1], a[2]], ())
    };
    let energy = |x: &[f64; 6]| body.energy(&Pose::new(&[x[0], x[1], x[2]]), &[x[3], x[4], x[5]]);
    let mut x = [0.4, 0.9, -0.7, 1.2, 0.3, -2.0];
    let mut e = energy(&x);
    for _ in 0..2000 {
        x = rk4::step(&x, 1e-3, f(&x), f).0;
        let e1 = energy(&x);
        assert!(e1 <= e + 1e-9);
        e = e1;
    }
}

fn seed_scenario(control_period: f64) -> Scenario {
    Scenario { control_period, ..Scenario::default() }
}

#[test]
fn seed_scenario_lands_in_the_reported_bands() {
    for tc in [0.001, 0.01] {
        let s = seed_scenario(tc);
        let out = simulate_scenario(&s, &Gains::default(), rng(1), None);
        let m = &out.metrics;
        assert!(!out.diverged());
        let peak = m.peak_force.unwrap();
        assert!((39.5..=43.5).contains(&peak), "T_c {tc}: peak {peak}");
        for j in [m.joint1_error_max_deg, m.joint3_error_max_deg] {
            assert!(j.unwrap() <= 0.2, "T_c {tc}: joint error {j:?}°");
        }
        assert!(m.ss_error_max_abs.unwrap() <= 0.5, "T_c {tc}: ss error {:?}", m.ss_error_max_abs);
        assert_eq!(m.contact_losses, Some(0), "T_c {tc}");
        assert!(m.rise_time.unwrap() < 0.1, "T_c {tc}: rise {:?}", m.rise_time);
        assert!(m.joint3_settle_time.unwrap() <= 0.5, "T_c {tc}: joint 3 settles at {:?}", m.joint3_settle_time);
    }
    // MODEL.md's independent figures: 42.3 N at 1 ms, 40.3 N at 10 ms.
    let p1 = simulate_scenario(&seed_scenario(0.001), &Gains::default(), rng(1), None).metrics.peak_force.unwrap();
    let p10 = simulate_scenario(&seed_scenario(0.01), &Gains::default(), rng(1), None).metrics.peak_force.unwrap();
    assert!((p1 - 42.3).abs() < 0.15, "peak at 1 ms {p1}");
    assert!((p10 - 40.3).abs() < 0.15, "peak at 10 ms {p10}");
}

/// MODEL.md's convergence rule: 1 % or the metric's absolute floor.
fn floor(metric: &str) -> f64 {
    match metric {
        "overshoot_pct" => 0.05,
        "joint1_error_max_deg" | "joint3_error_max_deg" | "joint2_error_max_mm" => 1e-3,
        m if m.ends_with("_time") => 1e-3,
        "contact_losses" => 0.0,
        _ => 0.01,
    }
}

#[test]
fn halving_the_step_changes_no_metric_beyond_the_rule() {
    let n = 10;
    for i in 0..n {
        let k = 6000.0 * (10.0f64).powf(i as f64 / (n - 1) as f64);
        let base = Scenario { wall_stiffness: k, stiffness_noise_std: 500.0, ..Scenario::default() };
        let fine = Scenario { substeps: base.substeps * 2, ..base.clone() };
        let a = simulate_scenario(&base, &Gains::default(), rng(i), None);
        let b = simulate_scenario(&fine, &Gains::default(), rng(i), None);
        assert!(!a.diverged() && !b.diverged());
        for &name in Metric::ALL {
            match (a.metrics.get(name), b.metrics.get(name)) {
                (Some(x), Some(y)) => {
                    let tol = (0.01 * y.abs()).max(floor(name.name()));
                    assert!((x - y).abs() <= tol, "k = {k:.0}: {name} {x} at h vs {y} at h/2");
                }
                (None, None) => {}
                (x, y) => panic!("k = {k:.0}: {name} exists at one step only: {x:?} vs {y:?}"),
            }
        }
    }
}

#[test]
fn a_diverged_run_is_flagged_with_null_metrics() {
    // A 60 ms controller on the stiffest wall chatters and blows up.
    let cases = [
        Scenario { control_period: 0.05, wall_stiffness: 60_000.0, ..Scenario::default() },
        Scenario { wall_stiffness: 60_000.0, ..Scenario::default() },
    ];
    let absurd = Gains::default().with("force_kp", 1e4).with("force_kd", 0.0);
    for (s, g) in [(&cases[0], Gains::default()), (&cases[1], absurd)] {
        let out = simulate_scenario(s, &g, rng(3), None);
        assert!(out.diverged(), "{s:?}");
        for &name in Metric::ALL {
            assert_eq!(out.metrics.get(name), None, "{name}");
        }
        // When and why: a grid time inside the run, and the first test failed.
        let RunStatus::Diverged { t: Some(t), cause: Some(cause) } = out.status else {
            panic!("a simulated divergence records its time and cause: {:?}", out.status)
        };
        assert!(t > 0.0 && t < s.duration, "{t}");
        assert!(out.failure().unwrap().starts_with("diverged at t = "), "{:?}", out.failure());
        assert!(out.failure().unwrap().ends_with(&cause.to_string()));
    }
    // A reference that leaves the workspace never runs: infeasible, not diverged.
    let far = Scenario { x_start: 20.0, ..Scenario::default() };
    let out = simulate_scenario(&far, &Gains::default(), rng(3), None);
    assert!(matches!(out.status, RunStatus::Infeasible(_)), "{:?}", out.status);
    assert!(out.diverged() && out.failure().unwrap().starts_with("infeasible: the reference"), "{:?}", out.failure());
}

#[test]
fn a_batch_computes_each_lane_bit_for_bit_like_a_single_run() {
    let gains = [Gains::default(), Gains { name: "fast".into(), ..Gains::default().with("force_ki", 5.0) }];
    let scen: Vec<Scenario> = (0..4)
        .map(|i| Scenario {
            duration: 2.0,
            wall_stiffness: 6000.0 + 15_000.0 * i as f64,
            stiffness_noise_std: 300.0 * i as f64,
            force_noise_std: 0.05 * i as f64,
            m3: 1.0 + 0.1 * i as f64,
            ..Scenario::default()
        })
        .collect();
    let reference = Reference::new(&scen[0]).unwrap();
    let inputs: Vec<RunInput> = scen
        .iter()
        .enumerate()
        .map(|(i, s)| RunInput { scenario: s, gains: &gains[i % 2], rng: rng(i as u64) })
        .collect();
    let batch = simulate_batch(&inputs, &reference);
    for (i, inp) in inputs.iter().enumerate() {
        let single = simulate(inp.scenario, inp.gains, &reference, rng(i as u64), None);
        for &name in Metric::ALL {
            let (a, b) = (batch[i].metrics.get(name), single.metrics.get(name));
            assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits), "lane {i}: {name}");
        }
        assert_eq!(batch[i].diverged(), single.diverged());
    }
    // A partial batch gives the same lanes.
    let part = simulate_batch(&inputs[1..3], &reference);
    assert_eq!(part, batch[1..3].to_vec());
}

#[test]
fn batches_of_up_to_sixteen_equal_single_runs_on_every_path_the_cpu_has() {
    let gains = [
        Gains::default(),
        Gains { name: "fast".into(), ..Gains::default().with("force_ki", 5.0) },
        Gains { name: "wild".into(), ..Gains::default().with("force_kp", 5000.0).with("force_kd", 0.0) },
    ];
    let scen: Vec<Scenario> = (0..16)
        .map(|i| Scenario {
            duration: 1.5,
            wall_stiffness: 6000.0 + 3_500.0 * i as f64,
            stiffness_noise_std: 150.0 * i as f64,
            force_noise_std: 0.02 * i as f64,
            m3: 1.0 + 0.05 * i as f64,
            ..Scenario::default()
        })
        .collect();
    let reference = Reference::new(&scen[0]).unwrap();
    let inputs: Vec<RunInput> = scen
        .iter()
        .enumerate()
        // The force loops of runs 7 and 12 are violently unstable: they stop
        // alone as diverged, their neighbours unaffected.
        .map(|(i, s)| RunInput {
            scenario: s,
            gains: &gains[if i == 7 || i == 12 { 2 } else { i % 2 }],
            rng: rng(100 + i as u64),
        })
        .collect();
    let singles: Vec<_> = inputs
        .iter()
        .enumerate()
        .map(|(i, inp)| simulate(inp.scenario, inp.gains, &reference, rng(100 + i as u64), None))
        .collect();
    assert!(singles[7].diverged() && !singles[6].diverged() && singles[12].diverged(), "{:?}", singles[7]);
    let mut ran = Vec::new();
    for path in SimdPath::ALL {
        if !path.available() {
            skipped!("the {path} path (this CPU lacks it); lanes checked on the others only");
            continue;
        }
        ran.push(path);
        // Full and partial batches of each kernel width (16, 8, 4), at any
        // offset.
        for (a, b) in [(0, 16), (0, 13), (3, 12), (7, 16), (0, 8), (8, 16), (1, 6), (2, 5), (11, 15), (3, 4), (15, 16)]
        {
            let got = simulate_batch_on(path, &inputs[a..b], &reference);
            assert_eq!(got, singles[a..b].to_vec(), "{path}: runs {a}..{b}");
        }
    }
    assert!(ran.contains(&SimdPath::Portable), "the portable path always runs");
}

#[test]
fn noise_changes_the_run_and_the_seed_reproduces_it() {
    let s = Scenario {
        duration: 3.0,
        stiffness_noise_std: 800.0,
        force_noise_std: 0.1,
        contact_threshold: 1.0,
        ..Scenario::default()
    };
    let a = simulate_scenario(&s, &Gains::default(), rng(5), None);
    let b = simulate_scenario(&s, &Gains::default(), rng(5), None);
    let c = simulate_scenario(&s, &Gains::default(), rng(6), None);
    assert_eq!(a, b);
    assert_ne!(a.metrics.ss_error_rms, c.metrics.ss_error_rms);
    assert!(close(a.metrics.peak_force.unwrap(), c.metrics.peak_force.unwrap(), 0.05));
}

#[test]
fn the_trace_follows_the_run() {
    let s = Scenario { duration: 1.0, ..Scenario::default() };
    let mut rows = Vec::new();
    let out = simulate_scenario(&s, &Gains::default(), rng(1), Some(&mut rows));
    assert_eq!(rows.len(), 1000);
    let peak = rows.iter().map(|r| r.f_n).fold(0.0, f64::max);
    assert!(peak <= out.metrics.peak_force.unwrap() + 1e-12);
    assert!(peak > 0.95 * out.metrics.peak_force.unwrap());
    let first_engaged = rows.iter().find(|r| r.engaged).unwrap();
    assert_eq!(Some(first_engaged.t), out.metrics.engage_time);
}

/// MODEL.md's controller-timing facts from an independent implementation:
/// the seed gains chatter against a 60000 N/m wall once T_c passes about
/// 10.9 ms, and the peak force tends to 43.4 N as T_c → 0.
#[test]
fn control_period_is_physics_stability_limit_and_continuous_limit() {
    let at = |tc: f64| {
        let s = Scenario { control_period: tc, wall_stiffness: 60_000.0, ..Scenario::default() };
        simulate_scenario(&s, &Gains::default(), rng(1), None)
    };
    let stable = at(0.0105);
    assert_eq!(stable.metrics.contact_losses, Some(0));
    assert!(stable.metrics.ss_error_max_abs.unwrap() < 0.5);
    let chatter = at(0.0115);
    assert!(!chatter.diverged(), "chatter is not divergence");
    assert!(chatter.metrics.contact_losses.unwrap() > 100, "{:?}", chatter.metrics.contact_losses);
    let fast = Scenario { control_period: 1e-4, ..Scenario::default() };
    let peak = simulate_scenario(&fast, &Gains::default(), rng(1), None).metrics.peak_force.unwrap();
    assert!((peak - 43.4).abs() < 0.15, "peak at T_c = 0.1 ms: {peak}");
}
