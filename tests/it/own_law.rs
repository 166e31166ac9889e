//! A control law of your own: the trait's surface is enough to write the
//! hybrid design again (and it then computes the built-in's bits on every
//! path), `examples/own_law.rs` runs a study through the same tables, report
//! and `rerun`, and a study naming a law the program lacks is refused.

use std::sync::Once;

use forcesweep::control::{ControlLaw, Gains, LawInput};
use forcesweep::model::real::{Real, lanes};
use forcesweep::model::{Scenario, Vec3};
use forcesweep::sim::{BATCH, LawError, Reference, RunInput, SimdPath, register_law, simulate, simulate_batch_on};
use forcesweep::study::sampling::{NOISE_STREAM, stream};

use crate::common::{bin, root, text};

#[allow(dead_code)]
#[path = "../../examples/own_law.rs"]
mod example;

/// The hybrid design (MODEL.md, "Controller") written by hand through the
/// trait.
struct Again;

struct AgainState<T> {
    gains: [T; 3],
    integral: T,
}

impl ControlLaw for Again {
    type State<T: Real> = AgainState<T>;

    #[inline(always)]
    fn start<T: Real>(&self, runs: &[(&Scenario, &Gains)]) -> AgainState<T> {
        let g = |k: &str| lanes::<T>(runs.iter().map(|(_, g)| g.get(k).unwrap()));
        AgainState { gains: [g("force_kp"), g("force_ki"), g("force_kd")], integral: T::splat(0.0) }
    }

    #[inline(always)]
    fn torque<T: Real>(&self, s: &mut AgainState<T>, x: &LawInput<'_, T>) -> Vec3<T> {
        let r = x.reading;
        let [kp, ki, kd] = s.gains;
        s.integral = T::select(r.engaged, s.integral + r.force_error * r.period, s.integral);
        let fux = -r.force[0] + kp * r.force_error + ki * s.integral - kd * x.velocity_x();
        let zero = T::splat(0.0);
        let (fux, fuy) = (T::select(r.engaged, fux, zero), T::select(r.engaged, -r.force[1], zero));
        let u = x.position_torque();
        [
            u[0] + x.jx[0] * fux + x.jy[0] * fuy,
            u[1] + x.jx[1] * fux + x.jy[1] * fuy,
            u[2] + x.jx[2] * fux + x.jy[2] * fuy,
        ]
    }
}

fn registered() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        register_law("hybrid-again", Again).unwrap();
        example::register();
    });
}

fn own(law: &str) -> Gains {
    Gains { name: law.into(), own_law: Some(law.into()), ..Gains::default() }
}

/// Sixteen runs over four walls, with the controller's model off the plant
/// (its own terms), a delayed filtered sensor and, in the seeking variant,
/// a link 2 mm short so the reference creeps to the wall.
fn scenarios(seek: bool) -> Vec<Scenario> {
    (0..BATCH)
        .map(|i| Scenario {
            wall_stiffness: 6000.0 + 15000.0 * (i % 4) as f64,
            stiffness_noise_std: 500.0,
            model_m3: 1.0 + 0.1 * (i % 3) as f64,
            sensor_delay: (i % 2) as u32,
            force_filter_time_constant: 0.002,
            a3: if seek { 0.998 } else { 1.0 },
            ..Scenario::default()
        })
        .collect()
}

#[test]
fn the_hybrid_design_written_through_the_trait_computes_the_built_in_bits_on_every_path() {
    registered();
    for seek in [false, true] {
        let scen = scenarios(seek);
        let reference = Reference::new(&scen[0]).unwrap();
        let mut built_in = Gains::default();
        let mut again = own("hybrid-again");
        if seek {
            for g in [&mut built_in, &mut again] {
                g.seek_speed = 0.005;
                g.seek_start = 1.0;
            }
        }
        let outcomes = |g: &Gains, path: SimdPath| {
            let lanes: Vec<RunInput> = scen
                .iter()
                .enumerate()
                .map(|(i, s)| RunInput { scenario: s, gains: g, rng: stream(i as u64, NOISE_STREAM) })
                .collect();
            format!("{:?}", simulate_batch_on(path, &lanes, &reference))
        };
        let want = outcomes(&built_in, SimdPath::Portable);
        for path in SimdPath::ALL.into_iter().filter(|p| p.available()) {
            assert_eq!(outcomes(&again, path), want, "{path}, seeking {seek}");
        }
        let scalar = |g: &Gains| format!("{:?}", simulate(&scen[3], g, &reference, stream(3, NOISE_STREAM), None));
        assert_eq!(scalar(&again), scalar(&built_in), "scalar, seeking {seek}");
        // The deadband is another law: it changes the runs.
        assert_ne!(outcomes(&own("deadband"), SimdPath::Portable), want);
    }
}

#[test]
fn a_name_that_is_taken_built_in_or_unusable_is_refused() {
    registered();
    assert_eq!(register_law("hybrid-again", Again), Err(LawError::Taken("hybrid-again".into())));
    assert_eq!(register_law("impedance", Again), Err(LawError::BuiltIn("impedance".into())));
    for bad in ["", "two words", "a/b", &"x".repeat(65)] {
        assert_eq!(register_law(bad, Again), Err(LawError::Name(bad.into())), "{bad:?}");
    }
}

#[test]
fn the_example_law_runs_a_study_through_the_tables_the_report_and_rerun() {
    registered();
    let dir = tempfile::tempdir().unwrap();
    let (out, report) = (dir.path().join("out"), dir.path().join("report"));
    let study = root().join("examples/own-law.toml");
    let main = |args: &[&std::ffi::OsStr]| {
        let mut all = vec![std::ffi::OsString::from("own_law")];
        all.extend(args.iter().map(|a| a.to_os_string()));
        format!("{:?}", forcesweep::cli::main_with(all))
    };
    let ok = format!("{:?}", std::process::ExitCode::SUCCESS);
    let run = ["run".as_ref(), study.as_os_str(), "--out".as_ref(), out.as_os_str(), "--report-dir".as_ref()];
    assert_eq!(main(&[&run[..], &[report.as_os_str(), "--quiet".as_ref()]].concat()), ok);
    for f in ["runs.parquet", "summary.parquet", "manifest.json", "study.toml"] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let stored = std::fs::read_to_string(out.join("study.toml")).unwrap();
    assert!(stored.contains("law = \"deadband\""), "{stored}");
    let page = std::fs::read_to_string(report.join("index.html")).unwrap();
    assert!(page.contains("deadband") && page.contains("seed"));
    // Run 1 is the deadband's (two gain sets, deadband second): re-simulated
    // alone on the scalar path, it is its row, bit for bit.
    assert_eq!(main(&["rerun".as_ref(), out.as_os_str(), "--run".as_ref(), "1".as_ref()]), ok);
    // The law's runs differ from the built-in's on the same points.
    let s = forcesweep::study::Study::load(&study).unwrap();
    let plan = forcesweep::study::Plan::new(&s);
    let rows = forcesweep::study::run_range(&s, &plan, 0..40, 1, &forcesweep::study::NoProgress).unwrap();
    let differ = rows.chunks(2).filter(|p| format!("{:?}", p[0].outcome) != format!("{:?}", p[1].outcome)).count();
    assert!(differ >= 15, "only {differ} of 20 points differ between seed and deadband");
}

#[test]
fn a_study_naming_a_law_the_program_lacks_is_refused_before_any_run() {
    let dir = tempfile::tempdir().unwrap();
    let study = root().join("examples/own-law.toml");
    let o = bin().current_dir(dir.path()).args(["run", study.to_str().unwrap(), "--out", "out"]).output().unwrap();
    let msg = text(&o);
    assert_eq!(o.status.code(), Some(2), "{msg}");
    assert!(msg.contains("own-law.toml: gains[1].law: `deadband` is not a control law this program knows"), "{msg}");
    assert!(msg.contains("examples/own_law.rs"), "{msg}");
    assert!(!dir.path().join("out").exists());
    let o = bin().args(["simulate", "--law", "deadband"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("--law deadband: not a control law this program knows (this program has none of its own)"),
        "{}",
        text(&o)
    );
}
