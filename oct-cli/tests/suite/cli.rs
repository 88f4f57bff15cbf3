//! The command lines on a small generated stream: outputs of the promised shapes, and a
//! correction that beats doing nothing.

use std::process::Command;

use ndarray::Axis;
use oct_core::io::npy;

/// The workspace's bundled sample: 16 frames of 832 x 256 with NURD, and its true warps.
const SAMPLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/data/sample_oct.npy");
const SAMPLE_WARP: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/data/sample_oct_warp.npy");

#[test]
fn denurd_corrects_the_sample_and_segment_reads_the_result_back() {
    let d = tempfile::tempdir().unwrap();
    let p = |n: &str| d.path().join(n).display().to_string();
    let out = Command::new(env!("CARGO_BIN_EXE_oct-denurd"))
        .args(["--input", SAMPLE, "--output", &p("c.npy"), "--warp-out", &p("w.npy")])
        .args(["--truth", SAMPLE_WARP, "--report", &p("report")])
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    let c = npy::read_f32(d.path().join("c.npy"), 3).unwrap();
    assert_eq!(c.shape(), &[16, 832, 256]);
    assert_eq!(npy::read_f32(d.path().join("w.npy"), 2).unwrap().shape(), &[16, 832]);
    for f in ["enface_before.png", "enface_after.png", "rgb_before.png", "rgb_after.png"] {
        assert!(d.path().join("report").join(f).exists(), "{f}");
    }
    // "uncorrected A px^2, corrected B px^2". The README's headline: 87.30 -> 0.23 px^2 on
    // the bundled sample (measured 2026-12-24); guarded within 2x.
    let mse = |log: &str| -> (f64, f64) {
        let line = log.lines().find(|l| l.starts_with("warp MSE")).expect("a warp MSE line");
        let nums: Vec<f64> = line.split_whitespace().filter_map(|w| w.parse().ok()).collect();
        assert!(nums.len() >= 2, "{line}");
        (nums[0], nums[1])
    };
    let (before, default) = mse(&log);
    assert!((before - 87.30).abs() < 0.01, "the sample changed: uncorrected {before} px^2");
    assert!(default <= 2.0 * 0.23, "default: {default} px^2, the README says 0.23");
    // The thesis fusion as printed (0.90 px^2 here) is worse than the default, and within
    // 2x of its own measurement.
    let thesis = Command::new(env!("CARGO_BIN_EXE_oct-denurd"))
        .args(["--input", SAMPLE, "--truth", SAMPLE_WARP, "--thesis"])
        .output()
        .unwrap();
    let tlog = String::from_utf8_lossy(&thesis.stdout).to_string() + &String::from_utf8_lossy(&thesis.stderr);
    assert!(thesis.status.success(), "{tlog}");
    let (_, fusion) = mse(&tlog);
    assert!(fusion <= 2.0 * 0.90, "thesis fusion: {fusion} px^2 (measured 0.90)");
    assert!(default < fusion, "the default ({default} px^2) must beat the thesis fusion ({fusion} px^2)");

    let out = Command::new(env!("CARGO_BIN_EXE_oct-segment"))
        .args(["--input", &p("c.npy"), "--model", "classical", "--out", &p("s.npy"), "--overlay", &p("pics")])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = npy::read_f32(d.path().join("s.npy"), 4).unwrap();
    assert_eq!(s.shape(), &[16, 2, 3, 832]);
    let side: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("s.json")).unwrap()).unwrap();
    assert_eq!(side["objects"], serde_json::json!(["sheath", "tissue"]));
    assert_eq!(side["frames"].as_array().unwrap().len(), 16);
    assert!(s.index_axis(Axis(0), 0).iter().all(|v| v.is_finite()));
    assert!(d.path().join("pics/overlay_007.png").exists());
}

#[test]
fn synth_writes_a_stream_with_its_truth_that_denurd_corrects() {
    let d = tempfile::tempdir().unwrap();
    let p = |n: &str| d.path().join(n).display().to_string();
    let out = Command::new(env!("CARGO_BIN_EXE_oct-synth"))
        .args(["--frames", "6", "--alines", "256", "--depth", "96", "--seed", "3"])
        .args(["--out", &p("v.npy"), "--truth", &p("w.npy"), "--surfaces", &p("s.npy")])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(npy::read_f32(d.path().join("v.npy"), 3).unwrap().shape(), &[6, 256, 96]);
    let truth = npy::read_f32(d.path().join("w.npy"), 2).unwrap();
    assert_eq!(truth.shape(), &[6, 256]);
    assert!(truth.index_axis(Axis(0), 0).iter().all(|&v| v == 0.0), "frame 0 is the reference");
    assert!(truth.iter().any(|&v| v.abs() > 0.5), "the later frames carry NURD");
    let out = Command::new(env!("CARGO_BIN_EXE_oct-denurd"))
        .args(["--input", &p("v.npy"), "--truth", &p("w.npy")])
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{log}{}", String::from_utf8_lossy(&out.stderr));
    let line = log.lines().find(|l| l.starts_with("warp MSE")).expect("a warp MSE line");
    let nums: Vec<f64> = line.split_whitespace().filter_map(|w| w.parse().ok()).collect();
    assert!(nums[1] < nums[0], "{line}");
}

/// A free TCP port on the loopback (bound and released: the robot binds it next).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// Starts `oct-robot` at `endpoint` logging into `log`, and waits until it listens.
fn start_robot(endpoint: &str, log: &std::path::Path, idle_s: &str) -> std::process::Child {
    let child = Command::new(env!("CARGO_BIN_EXE_oct-robot"))
        .args(["--listen", endpoint, "--idle-s", idle_s, "--log", &log.display().to_string()])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let port: u16 = endpoint.rsplit(':').next().unwrap().parse().unwrap();
    let start = std::time::Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(start.elapsed().as_secs() < 20, "oct-robot did not listen at {endpoint}");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child
}

/// A 400-frame stream of 128 x 96 (13 s at 30 Hz), for sessions to interrupt.
fn long_stream(dir: &std::path::Path) -> std::path::PathBuf {
    let stream = dir.join("long.npy");
    let frames =
        ndarray::Array3::<u8>::from_shape_fn((400, 128, 96), |(k, i, z)| ((i * 5 + z * 3 + k) % 180) as u8 + 30);
    npy::write(&stream, frames.view().into_dyn(), oct_core::io::WriteMode::CreateNew).unwrap();
    stream
}

/// Waits until the robot's log holds `n` commands (at most 30 s).
fn wait_for_commands(log: &std::path::Path, n: usize) {
    let start = std::time::Instant::now();
    while logged(log).len() < n {
        assert!(start.elapsed().as_secs() < 30, "no commands reached the robot");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

fn logged(log: &std::path::Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(log).unwrap_or_default().lines().filter_map(|l| serde_json::from_str(l).ok()).collect()
}

#[test]
fn the_loop_commands_a_robot_in_another_process_and_stops_when_it_dies() {
    let d = tempfile::tempdir().unwrap();
    // 1. The sample through the loop, its commands to oct-robot over loopback TCP.
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let log = d.path().join("commands.jsonl");
    let mut robot = start_robot(&endpoint, &log, "1");
    let out = Command::new(env!("CARGO_BIN_EXE_oct-run"))
        .args(["--source", SAMPLE, "--robot", "zenoh", "--connect", &endpoint, "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["commands"], 16);
    assert!(robot.wait().unwrap().success(), "the robot ends after its idle time");
    let seqs: Vec<u64> =
        logged(&log).iter().filter(|c| c["mode"] != "hold").map(|c| c["seq"].as_u64().unwrap()).collect();
    assert_eq!(seqs, (1..=16).collect::<Vec<_>>(), "every command arrived, in order");

    // 2. A robot that dies mid-session: the loop stops commanding it with a clear message.
    let stream = long_stream(d.path());
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let log = d.path().join("commands2.jsonl");
    let mut robot = start_robot(&endpoint, &log, "30");
    let run = Command::new(env!("CARGO_BIN_EXE_oct-run"))
        .args(["--source", &stream.display().to_string(), "--rate", "30", "--robot", "zenoh", "--connect", &endpoint])
        .args(["--record", &d.path().join("rec").display().to_string()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_commands(&log, 10);
    robot.kill().unwrap();
    robot.wait().unwrap();
    let killed_at = std::time::Instant::now();
    let out = run.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "the loop must not carry on: {err}");
    assert!(err.contains("did not acknowledge") && err.contains("stopped commanding"), "{err}");
    assert!(killed_at.elapsed().as_secs() < 10, "it stopped {:?} after the kill", killed_at.elapsed());
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("rec/manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["complete"], false);
    assert!(manifest["stopped_by"].as_str().unwrap().contains("did not acknowledge"));
    assert!(manifest["summary"]["commands"].as_u64().unwrap() < 400);
}

#[test]
fn a_robot_holds_on_its_own_when_the_loop_dies() {
    let d = tempfile::tempdir().unwrap();
    let stream = long_stream(d.path());
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let log = d.path().join("commands.jsonl");
    let mut robot = start_robot(&endpoint, &log, "1");
    let mut run = Command::new(env!("CARGO_BIN_EXE_oct-run"))
        .args(["--source", &stream.display().to_string(), "--rate", "30", "--robot", "zenoh", "--connect", &endpoint])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    wait_for_commands(&log, 10);
    run.kill().unwrap();
    run.wait().unwrap();
    assert!(robot.wait().unwrap().success());
    let cmds = logged(&log);
    let last = cmds.last().unwrap();
    assert_eq!(last["mode"], "hold", "the robot's own hold ends the log: {last}");
    assert_eq!(last["speed"], 0.0);
    // Its own hold carries the last command's number: no new command came.
    assert_eq!(last["seq"], cmds[cmds.len() - 2]["seq"], "{last}");
    let own = cmds.windows(2).filter(|w| w[1]["seq"] == w[0]["seq"]).count();
    assert_eq!(own, 1, "one hold on its own");
}

/// `oct-segment --labelme` writes pre-labels that `train-acenet --data` reads back as the
/// boundaries the encoder found (sheath outer line, tissue surface, absent along the bottom).
#[test]
fn segment_prelabels_round_trip_through_the_training_reader() {
    let d = tempfile::tempdir().unwrap();
    let p = |n: &str| d.path().join(n).display().to_string();
    let out = Command::new(env!("CARGO_BIN_EXE_oct-segment"))
        .args(["--input", SAMPLE, "--out", &p("s.npy"), "--labelme", &p("pre")])
        .args(["--labelme-step", "1"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = npy::read_f32(d.path().join("s.npy"), 4).unwrap();
    let side: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("s.json")).unwrap()).unwrap();
    assert_eq!(side["model"], "classical", "the default model is the classical encoder");
    let objects = oct_acenet::data::Task::Oct.objects();
    let labels = oct_acenet::labelme::PolarLabels::identity();
    let samples =
        oct_acenet::data::load_folder(&d.path().join("pre"), objects, oct_acenet::data::Layout::Auto, &labels, 64, 64)
            .unwrap();
    assert_eq!(samples.len(), 16);
    let (sheath, mucosa) =
        (objects.iter().position(|o| *o == "sheath").unwrap(), objects.iter().position(|o| *o == "mucosa").unwrap());
    for (k, sample) in samples.iter().enumerate() {
        let known = sample.supervision.known(sheath);
        assert!(known.lower && !known.upper, "the sheath label trains the outer boundary");
        let back = &sample.surfaces.surfaces()[sheath];
        let tissue = &sample.surfaces.surfaces()[mucosa];
        let mut worst = 0f32;
        for i in 0..832 {
            worst = worst.max((back.lower()[i] - s[[k, 0, 1, i]]).abs());
            let present = s[[k, 1, 2, i]] >= oct_acenet::metrics::PRESENCE_THRESHOLD;
            assert_eq!(tissue.is_present(i), present, "frame {k} A-line {i}: presence read back");
            if present {
                worst = worst.max((tissue.upper()[i] - s[[k, 1, 0, i]]).abs());
            }
        }
        // 8-bit PNG aside, the contours are written to 1e-6 px by serde.
        assert!(worst < 0.01, "frame {k}: {worst} px between the pre-label and the segmentation");
    }
    let flags: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("pre/frame_0000.json")).unwrap()).unwrap();
    assert!(flags["flags"]["check_first"].is_boolean());
    // A second run refuses to replace the pre-labels.
    let again = Command::new(env!("CARGO_BIN_EXE_oct-segment"))
        .args(["--input", SAMPLE, "--model", "classical", "--out", &p("t.npy"), "--labelme", &p("pre")])
        .output()
        .unwrap();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("frame_0000.png exists"));
}

/// "Worse than doing nothing" is flagged with exit status 3. A catheter stream without
/// NURD (seed 0, 24 frames of 256 x 128), corrected by the thesis fusion with its sheath
/// FFT pointed at a band below the tissue (depth 110..128, speckle and noise only): the
/// rotations it measures there are noise, and the output changes about twice as much from
/// frame to frame as the input (measured 1.68e-3 vs 9.56e-4 on 2026-12-24). The same
/// stream with the default settings is left steadier (exit 0). The corrected stream is
/// still written: the status is the warning.
#[test]
fn denurd_exits_3_when_its_correction_makes_the_stream_worse() {
    let d = tempfile::tempdir().unwrap();
    let p = |n: &str| d.path().join(n).display().to_string();
    let synth = Command::new(env!("CARGO_BIN_EXE_oct-synth"))
        .args(["--frames", "24", "--alines", "256", "--depth", "128", "--nurd", "none", "--kind", "catheter"])
        .args(["--out", &p("still.npy")])
        .output()
        .unwrap();
    assert!(synth.status.success(), "{}", String::from_utf8_lossy(&synth.stderr));
    let denurd = |extra: &[&str], out: &str| {
        let o = Command::new(env!("CARGO_BIN_EXE_oct-denurd"))
            .args(["--input", &p("still.npy"), "--output", &p(out)])
            .args(extra)
            .output()
            .unwrap();
        (o.status.code(), String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr))
    };
    let change = |log: &str| -> (f64, f64) {
        let line = log.lines().find(|l| l.starts_with("frame-to-frame change")).expect("a change line");
        let nums: Vec<f64> = line.split([' ', ',']).filter_map(|w| w.parse().ok()).collect();
        (nums[0], nums[1])
    };
    let (code, log) = denurd(&["--thesis", "--band", "110:128"], "worse.npy");
    assert_eq!(code, Some(3), "{log}");
    assert!(log.contains("made it worse and should not be trusted"), "{log}");
    let (input, corrected) = change(&log);
    assert!(corrected > 1.3 * input, "the wrong band should make it clearly worse: {input:e} -> {corrected:e}");
    assert_eq!(npy::read_f32(d.path().join("worse.npy"), 3).unwrap().shape(), &[24, 256, 128]);
    let (code, log) = denurd(&[], "fine.npy");
    assert_eq!(code, Some(0), "{log}");
    let (input, corrected) = change(&log);
    assert!(corrected < input, "{input:e} -> {corrected:e}");
}
