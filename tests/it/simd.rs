//! The SIMD paths: byte-identical tables whichever path ran, the environment
//! variable that forces one, the manifest that records it, and no fused
//! multiply-add in any compiled kernel.

use std::path::Path;

use forcesweep::sim::{SIMD_ENV, SimdPath};

use crate::common::{bin, root, small_study, study_file, text};

/// Runs `study` with `FORCESWEEP_SIMD=path` into `dir/out`; returns the bytes
/// of its runs and summary tables, after checking the manifest names `path`.
fn tables_on(path: SimdPath, study: &Path, dir: &Path, out: &str) -> (Vec<u8>, Vec<u8>) {
    let o = bin()
        .current_dir(dir)
        .env(SIMD_ENV, path.name())
        .args(["run", study.to_str().unwrap(), "--out", out, "--no-report", "--quiet"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{path}: {}", text(&o));
    let d = dir.join(out);
    let manifest: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["simd"], path.name(), "the manifest records the path that ran");
    (std::fs::read(d.join("runs.parquet")).unwrap(), std::fs::read(d.join("summary.parquet")).unwrap())
}

/// The studies compared: the CI gate (32 runs: two full batches of
/// sixteen), and studies of 13, 11 and 9 points with two gain sets (26, 22
/// and 18 runs: a batch of sixteen, then a partial last batch of 10, 6 and 2
/// runs, which go on sixteen, eight and four lanes; on `avx2`, batches of
/// eight, then 2, 6 and 2 runs on four, eight and four lanes) with payload,
/// link length, sensor delay, filter and bias varied per run.
fn studies(dir: &Path) -> Vec<std::path::PathBuf> {
    let uncertain = |points: u32| {
        small_study("simd", points, "random").replace(
            "[tolerance]",
            "[vary.m3]\nuniform = [0.8, 1.6]\n[vary.a3]\nuniform = [0.996, 1.004]\n\
             [vary.sensor_delay]\nvalues = [0, 1, 2, 3]\n[vary.force_bias]\nuniform = [-0.3, 0.3]\n\
             [vary.force_filter_time_constant]\nuniform = [0.0, 0.01]\n\n[tolerance]",
        )
    };
    let mut all = vec![root().join("studies/ci.toml")];
    for points in [13, 11, 9] {
        all.push(study_file(dir, &format!("u{points}.toml"), &uncertain(points)));
    }
    all
}

/// Compares the tables of `path` with the portable path's on every study.
fn same_tables_as_portable(path: SimdPath) {
    let dir = tempfile::tempdir().unwrap();
    for (i, study) in studies(dir.path()).iter().enumerate() {
        let base = tables_on(SimdPath::Portable, study, dir.path(), &format!("portable-{i}"));
        let got = tables_on(path, study, dir.path(), &format!("{}-{i}", path.name()));
        assert!(base.0 == got.0, "{}: runs.parquet differs between portable and {path}", study.display());
        assert!(base.1 == got.1, "{}: summary.parquet differs between portable and {path}", study.display());
    }
}

#[test]
fn avx512_tables_are_byte_identical_to_the_portable_path() {
    if !SimdPath::Avx512.available() {
        skipped!("avx512 byte-identity: this CPU has no AVX-512F (is_x86_feature_detected!(\"avx512f\") is false)");
        return;
    }
    same_tables_as_portable(SimdPath::Avx512);
}

#[test]
fn avx2_tables_are_byte_identical_to_the_portable_path() {
    if !SimdPath::Avx2.available() {
        skipped!("avx2 byte-identity: this CPU has no AVX2 (is_x86_feature_detected!(\"avx2\") is false)");
        return;
    }
    same_tables_as_portable(SimdPath::Avx2);
}

#[test]
fn a_path_the_cpu_lacks_or_an_unknown_name_is_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let study = study_file(dir.path(), "s.toml", &small_study("refuse", 2, "random"));
    let mut names: Vec<&str> = SimdPath::ALL.iter().filter(|p| !p.available()).map(|p| p.name()).collect();
    names.push("sse9");
    for name in names {
        let o = bin()
            .current_dir(dir.path())
            .env(SIMD_ENV, name)
            .args(["run", study.to_str().unwrap(), "--out", "d", "--no-report", "--quiet"])
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{name}: {}", text(&o));
        assert!(text(&o).contains(SIMD_ENV), "{name}: {}", text(&o));
        assert!(!dir.path().join("d").exists(), "{name}: wrote output");
    }
}

/// The instructions of the function whose symbol contains `name`, from
/// `objdump -d` of the binary.
fn disassembly<'a>(dump: &'a str, name: &str) -> Vec<&'a str> {
    let mut out = Vec::new();
    let mut inside = false;
    for line in dump.lines() {
        if line.ends_with(">:") {
            inside = line.contains("forcesweep") && line.contains(name);
        } else if inside {
            out.push(line);
        }
    }
    out
}

#[test]
fn no_fma_in_the_kernel_and_each_path_uses_its_registers() {
    let exe = env!("CARGO_BIN_EXE_forcesweep");
    let dump = match std::process::Command::new("objdump").args(["-d", "-C", "--no-show-raw-insn", exe]).output() {
        Ok(o) if o.status.success() => String::from_utf8_lossy(&o.stdout).into_owned(),
        other => {
            // CI installs binutils (.ci/run): there a missing objdump is a failure, not a skip.
            assert!(std::env::var_os("CI").is_none(), "objdump (binutils) could not disassemble the binary: {other:?}");
            skipped!("no-FMA check: objdump (binutils) could not disassemble the binary: {other:?}");
            return;
        }
    };
    // `apart_*`: the requirements' tile work, run out of the kernel in a
    // function compiled for the same instruction set (`Real::apart`).
    for (kernel, register) in [
        ("kernel_avx512", "%zmm"),
        ("kernel_avx2", "%ymm"),
        ("kernel_portable", "%xmm"),
        ("apart_avx512", "%zmm"),
        ("apart_avx2", "%ymm"),
    ] {
        let code = disassembly(&dump, kernel);
        assert!(code.len() > 1000, "{kernel}: not found in the binary (or not the whole kernel): {} lines", code.len());
        let fused: Vec<&&str> =
            code.iter().filter(|l| l.contains("vfmadd") || l.contains("vfmsub") || l.contains("vfnm")).collect();
        assert!(fused.is_empty(), "{kernel}: fused multiply-add changes results: {:?}", &fused[..fused.len().min(5)]);
        assert!(code.iter().any(|l| l.contains(register)), "{kernel}: no {register} registers");
    }
    // Every lane operation is inlined into its kernel: a generic function
    // left out of line is compiled without the kernel's instruction set, so
    // its intrinsics become calls (an order of magnitude slower, same bits).
    // Calls left are to scalar code: the noise RNG, allocation, the rare
    // per-lane metric events.
    for kernel in ["kernel_avx512", "kernel_avx2", "apart_avx512", "apart_avx2"] {
        let calls: Vec<&str> = disassembly(&dump, kernel)
            .into_iter()
            .filter(|l| l.contains("call"))
            .filter(|l| {
                // The callee's path, `<path<generics>>` or `<<type as trait>::fn>`.
                let callee = l.split_once('<').map_or("", |(_, c)| c.trim_start_matches('<'));
                !callee.starts_with("forcesweep::model::x86::apart_")
                    && ["core::core_arch", "core::array", "forcesweep::model", "forcesweep::control", "forcesweep::sim"]
                        .iter()
                        .any(|bad| callee.starts_with(bad))
            })
            .collect();
        assert!(calls.is_empty(), "{kernel}: lane operations called out of line: {calls:?}");
    }
    let portable = disassembly(&dump, "kernel_portable");
    assert!(!portable.iter().any(|l| l.contains("%ymm") || l.contains("%zmm")), "the portable path needs AVX");
}

/// Runs `study` under `qemu-x86_64 -cpu CPU` into `dir/out`; the manifest's
/// SIMD path and the runs table, or `None` when qemu-user is not installed.
fn under_qemu(cpu: &str, study: &Path, dir: &Path, out: &str) -> Option<(String, Vec<u8>)> {
    let o = std::process::Command::new("qemu-x86_64")
        .current_dir(dir)
        .args(["-cpu", cpu, env!("CARGO_BIN_EXE_forcesweep")])
        .args(["run", study.to_str().unwrap(), "--out", out, "--no-report", "--quiet"])
        .env_remove(SIMD_ENV)
        .output()
        .ok()?;
    assert!(o.status.success(), "under qemu -cpu {cpu}: {}", text(&o));
    let d = dir.join(out);
    let manifest: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("manifest.json")).unwrap()).unwrap();
    Some((manifest["simd"].as_str().unwrap().to_owned(), std::fs::read(d.join("runs.parquet")).unwrap()))
}

#[test]
fn on_a_cpu_without_avx2_the_binary_runs_the_portable_path_with_the_same_bits() {
    // qemu-user (Debian's qemu-user, installed by .ci/run) emulates a CPU of
    // our choosing: `qemu64` has SSE2 and no AVX, `max` has AVX2 (QEMU's
    // emulator has no AVX-512: it drops that flag with a warning).
    let dir = tempfile::tempdir().unwrap();
    let study = study_file(dir.path(), "s.toml", &small_study("qemu", 6, "random"));
    let native = tables_on(SimdPath::Portable, &study, dir.path(), "native").0;
    let Some((path, runs)) = under_qemu("qemu64", &study, dir.path(), "qemu64") else {
        skipped!("the pre-AVX2 CPU check: qemu-x86_64 (Debian's qemu-user) is not installed");
        return;
    };
    assert_eq!(path, "portable", "a CPU without AVX2 runs the portable path");
    assert!(runs == native, "runs.parquet differs between the emulated pre-AVX2 CPU and this one");
    let (path, runs) = under_qemu("max", &study, dir.path(), "max").unwrap();
    assert_eq!(path, "avx2", "QEMU's `max` CPU has AVX2 and no AVX-512");
    assert!(runs == native, "runs.parquet differs between the emulated AVX2 CPU and this one");
}

#[test]
fn no_binary_takes_its_elementary_functions_from_the_c_library() {
    // glibc's exp, log, sin, ... differ in the last bit between CPUs with and
    // without FMA; src/model/libm.rs defines them, and the linker must have
    // bound every reference to those definitions, in the program and in this
    // test binary alike.
    let names = ["exp", "log", "log1p", "expm1", "pow", "sin", "cos", "sincos", "tan", "atan", "atan2", "hypot"];
    for exe in [std::path::PathBuf::from(env!("CARGO_BIN_EXE_forcesweep")), std::env::current_exe().unwrap()] {
        let o = match std::process::Command::new("nm").args(["-D", "--undefined-only"]).arg(&exe).output() {
            Ok(o) if o.status.success() => o,
            other => {
                skipped!("libm binding check: nm (binutils) could not read {}: {other:?}", exe.display());
                return;
            }
        };
        let imports = String::from_utf8_lossy(&o.stdout);
        let from_libc: Vec<&str> = imports
            .lines()
            .filter_map(|l| l.split_whitespace().last())
            .filter(|sym| names.contains(&sym.split('@').next().unwrap_or("")))
            .collect();
        assert!(from_libc.is_empty(), "{} imports {from_libc:?} from the C library", exe.display());
        // And the definitions are there (a check that reads the right table).
        let defined = std::process::Command::new("nm").arg("--defined-only").arg(&exe).output().unwrap();
        let defined = String::from_utf8_lossy(&defined.stdout);
        assert!(defined.lines().any(|l| l.ends_with(" T log")), "{}: no `log` defined", exe.display());
    }
}
