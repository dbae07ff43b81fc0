//! The analyses against independent recomputations from `run_script` traces of tiny policies
//! trained here (a few PPO iterations: they skate badly, but every number must still be the
//! one the rollouts recorded).

use std::ops::ControlFlow;
use std::sync::OnceLock;

use skate_analysis::rollout::{self, WorldMode, planar_speed, wrap_pi};
use skate_analysis::{AnalysisError, dircot, heading, replay, stop};
use skate_sim::{CommandFrame, DesignSpace};
use skate_trainer::eval::run_script;
use skate_trainer::{CommandScript, DesignSpec, Policy, Segment, TrainConfig};

fn tiny(design: DesignSpec, frame: CommandFrame, seed: u64) -> TrainConfig {
    let mut cfg = TrainConfig::new(design);
    cfg.env.command_frame = frame;
    cfg.budget.iterations = 3;
    cfg.budget.num_envs = 16;
    cfg.ppo.num_steps_per_env = 8;
    cfg.ppo.num_mini_batches = 2;
    cfg.ppo.num_learning_epochs = 2;
    cfg.ppo.actor_hidden_dims = vec![32, 32];
    cfg.ppo.critic_hidden_dims = vec![32, 32];
    cfg.ppo.threads = 1;
    cfg.threads = 2;
    cfg.checkpoint_every = 0;
    cfg.objective.window_steps = 20;
    cfg.seed = seed;
    cfg
}

struct Trained {
    base: Vec<u8>,
    world: Vec<u8>,
    plain: Vec<u8>,
}

fn trained() -> &'static Trained {
    static T: OnceLock<Trained> = OnceLock::new();
    T.get_or_init(|| {
        let wheels = || DesignSpec::Wheels {
            space: DesignSpace::OneD,
            params: vec![0.35],
        };
        let one = |cfg: TrainConfig| {
            let dir = tempfile::tempdir().unwrap();
            let s =
                skate_trainer::train(&cfg, dir.path(), &mut |_| ControlFlow::Continue(())).unwrap();
            std::fs::read(&s.checkpoint).unwrap()
        };
        Trained {
            base: one(tiny(wheels(), CommandFrame::Base, 1)),
            world: one(tiny(wheels(), CommandFrame::World, 2)),
            plain: one(tiny(DesignSpec::Plain, CommandFrame::Base, 3)),
        }
    })
}

fn base() -> Policy {
    Policy::from_bytes(&trained().base).unwrap()
}
fn world() -> Policy {
    Policy::from_bytes(&trained().world).unwrap()
}
fn plain() -> Policy {
    Policy::from_bytes(&trained().plain).unwrap()
}

fn seg(duration: f32, command: [f32; 3]) -> Segment {
    Segment { duration, command }
}

#[test]
fn dircot_rows_equal_the_mean_cot_of_an_independent_run_script_trace() {
    let cfg = dircot::DirCotConfig {
        step_deg: 90.0,
        spin_up_s: 1.0,
        measure_s: 1.5,
        parallel: false,
        ..Default::default()
    };
    for (label, policy) in [("base", base()), ("plain", plain())] {
        let rows = dircot::run_one(&policy, label, &cfg).unwrap();
        assert_eq!(
            rows.iter().map(|r| r.direction_deg).collect::<Vec<_>>(),
            vec![0.0, 90.0, 180.0, 270.0]
        );
        let csv = dircot::csv(&rows);
        assert_eq!(csv.lines().count(), 5, "{csv}");
        for r in &rows {
            let a = r.direction_deg.to_radians();
            let cmd = [1.5f32 * a.cos() as f32, 1.5f32 * a.sin() as f32, 0.0];
            let script = CommandScript {
                initial_yaw: 0.0,
                initial_velocity: [0.0; 3],
                segments: vec![seg(1.0, cmd), seg(1.5, cmd)],
            };
            let (_, tr) = run_script(&policy, &script, 0).unwrap();
            let fell = tr.iter().any(|s| s.failed);
            assert_eq!(r.fell, fell, "{label} {}", r.direction_deg);
            if fell {
                assert!(r.cot.is_nan());
                continue;
            }
            // the measured window: the 75 steps starting at t = 1.0 s
            let window: Vec<_> = tr.iter().filter(|s| s.t > 1.0 + 1e-4).collect();
            assert_eq!(window.len(), 75);
            assert_eq!(r.measured_steps, 75);
            let cot = window.iter().map(|s| s.cot as f64).sum::<f64>() / 75.0;
            let speed = window.iter().map(|s| planar_speed(s)).sum::<f64>() / 75.0;
            let lin = window.iter().map(|s| s.lin_err as f64).sum::<f64>() / 75.0;
            assert!(
                (r.cot - cot).abs() <= 1e-9 * cot.abs().max(1.0),
                "{} vs {cot}",
                r.cot
            );
            assert!((r.speed - speed).abs() < 1e-9);
            assert!((r.lin_err - lin).abs() < 1e-9);
            assert!(r.cot.is_finite() && r.cot > 0.0);
            // the CSV carries the same number
            let line = csv
                .lines()
                .find(|l| l.starts_with(&format!("{},{label},", r.direction_deg)))
                .unwrap();
            let c: f64 = line.split(',').nth(2).unwrap().parse().unwrap();
            assert!((c - cot).abs() <= 1e-6 * cot.max(1.0), "{line}");
        }
    }
}

#[test]
fn world_policies_hold_the_body_frame_command() {
    let p = world();
    let script = CommandScript {
        initial_yaw: 0.3,
        initial_velocity: [0.5, 0.0, 0.0],
        segments: vec![seg(0.6, [0.0, 1.0, 0.2]), seg(0.6, [1.0, 0.5, 0.0])],
    };
    // the re-implemented loop with the identity is run_script bit for bit
    let (_, a) = run_script(&p, &script, 7).unwrap();
    let b = rollout::rotated(&p, &script, 7, |c, _| c).unwrap();
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.position, y.position);
        assert_eq!(x.rotation, y.rotation);
        assert_eq!(x.cot.to_bits(), y.cot.to_bits());
    }
    // hold-body: the command of step k is the body command rotated by the heading before it
    let h = rollout::trace(&p, &script, 7, WorldMode::HoldBody).unwrap();
    assert!(h.len() > 10);
    for k in 1..h.len() {
        let yaw = h[k - 1].yaw;
        let body = script.segments[h[k].segment].command;
        let (s, c) = yaw.sin_cos();
        let want = [c * body[0] - s * body[1], s * body[0] + c * body[1]];
        assert!((h[k].command[0] - want[0]).abs() < 1e-5);
        assert!((h[k].command[1] - want[1]).abs() < 1e-5);
        assert_eq!(h[k].command[2], body[2]);
    }
    // a Base Frame policy ignores the mode
    let bp = base();
    let x = rollout::trace(&bp, &script, 7, WorldMode::HoldBody).unwrap();
    let (_, y) = run_script(&bp, &script, 7).unwrap();
    assert_eq!(x.last().unwrap().position, y.last().unwrap().position);
}

#[test]
fn stop_time_is_the_first_slow_step_after_the_zero_command() {
    let mut cfg = stop::StopConfig {
        speed: 2.0,
        steady_s: 1.0,
        window_s: 2.0,
        threshold: 0.1,
        seed: 0,
    };
    let script = CommandScript {
        initial_yaw: 0.0,
        initial_velocity: [2.0, 0.0, 0.0],
        segments: vec![seg(1.0, [2.0, 0.0, 0.0]), seg(2.0, [0.0; 3])],
    };
    for (label, p) in [("base", base()), ("world", world()), ("plain", plain())] {
        let (_, tr) = run_script(&p, &script, 0).unwrap();
        // the last step of the forward segment ends at the zero command
        let k0 = tr.iter().rposition(|s| s.segment == 0).unwrap();
        for thr in [0.1, 0.5, 1.5] {
            cfg.threshold = thr;
            let (r, series) = stop::run_one(&p, label, &cfg).unwrap();
            if tr.iter().any(|s| s.segment == 1) {
                assert_eq!(r.command_time_s, tr[k0].t as f64);
                assert!((r.speed_at_command - planar_speed(&tr[k0])).abs() < 1e-12);
            } else {
                // fell before the zero command: the scripted time, no speed at the command
                assert!(tr.last().unwrap().failed);
                assert_eq!(r.command_time_s, 1.0);
                assert!(r.speed_at_command.is_nan());
                assert_eq!(r.outcome, "fell before stopping");
            }
            let first = tr
                .iter()
                .enumerate()
                .find(|(_, s)| s.t > 1.0 + 1e-4 && !s.failed && planar_speed(s) < thr);
            match first {
                Some((k, s)) => {
                    assert!(r.stopped, "{label} {thr}");
                    let t = r.stop_time_s.unwrap();
                    assert!((t - (s.t as f64 - tr[k0].t as f64)).abs() < 1e-9, "{t}");
                    let d = (s.position[0] as f64 - tr[k0].position[0] as f64)
                        .hypot(s.position[1] as f64 - tr[k0].position[1] as f64);
                    assert!((r.stop_distance_m.unwrap() - d).abs() < 1e-9);
                    assert!(r.path_length_m.unwrap() >= d - 1e-9);
                    // the skid from the zero command to the stop: the trace's own per-step slip
                    let slip: f64 = tr[k0 + 1..=k].iter().map(|s| s.slip_distance as f64).sum();
                    let roll: f64 = tr[k0 + 1..=k].iter().map(|s| s.roll_distance as f64).sum();
                    assert!((r.slip_to_stop_m.unwrap() - slip).abs() < 1e-9);
                    if slip + roll > 0.0 {
                        let share = r.slip_share_to_stop.unwrap();
                        assert!((share - slip / (slip + roll)).abs() < 1e-12);
                    }
                    assert!(k > k0);
                    assert_eq!(r.outcome, "stopped");
                }
                None => {
                    assert!(!r.stopped, "{label} {thr}");
                    assert_eq!(r.stop_time_s, None);
                    assert_ne!(r.outcome, "stopped");
                }
            }
            assert_eq!(series.points.len(), tr.iter().filter(|s| !s.failed).count());
        }
        // a threshold no speed is below: reported as never stopped, not as a number
        cfg.threshold = 1e-9;
        let (r, _) = stop::run_one(&p, label, &cfg).unwrap();
        assert!(!r.stopped && r.stop_time_s.is_none() && r.stop_distance_m.is_none());
        let csv = stop::csv(&[r]);
        assert!(
            csv.contains("never stopped within the window") || csv.contains("fell before stopping"),
            "{csv}"
        );
        // any speed is below a huge one: the first step of the window
        cfg.threshold = 100.0;
        let (r, _) = stop::run_one(&p, label, &cfg).unwrap();
        if tr.len() > 50 && !tr[50].failed {
            assert!(
                (r.stop_time_s.unwrap() - 0.02).abs() < 1e-6,
                "{:?}",
                r.stop_time_s
            );
        } else {
            assert!(r.fell && !r.stopped);
        }
    }
}

#[test]
fn heading_histogram_counts_match_a_recomputation() {
    let p = world();
    let script = CommandScript {
        initial_yaw: 0.0,
        initial_velocity: [1.2, 0.3, 0.0],
        segments: vec![
            seg(1.5, [1.0, 0.0, 0.0]),
            seg(1.5, [0.0, 1.0, 0.0]),
            seg(1.5, [-1.0, -0.5, 0.0]),
        ],
    };
    let cfg = heading::HeadingConfig {
        min_speed: 0.05,
        bin_deg: 15.0,
        settle_s: 0.3,
        script: Some(script.clone()),
        ..Default::default()
    };
    let r = heading::run_one(&p, "world", &cfg).unwrap();
    let (_, tr) = run_script(&p, &script, 0).unwrap();
    let starts = [0.0f64, 1.5, 3.0];
    let mut counts = vec![0usize; 24];
    let mut n = 0;
    let mut abs_sum = 0.0;
    let mut within = 0;
    for s in tr.iter().filter(|s| !s.failed) {
        let v = (s.v_world[0] as f64).hypot(s.v_world[1] as f64);
        if v <= 0.05 || (s.t as f64) - starts[s.segment] <= 0.3 + 1e-6 {
            continue;
        }
        let a =
            wrap_pi((s.v_world[1] as f64).atan2(s.v_world[0] as f64) - s.yaw as f64).to_degrees();
        let k = (((a + 180.0) / 15.0).floor() as usize).min(23);
        counts[k] += 1;
        n += 1;
        abs_sum += a.abs();
        within += (a.abs() <= 15.0) as usize;
    }
    assert!(
        n > 20,
        "too few qualifying steps ({n}) for a meaningful check"
    );
    assert_eq!(r.qualifying, n);
    assert_eq!(r.counts.iter().sum::<usize>(), n);
    assert_eq!(r.counts, counts);
    assert!((r.mean_abs_deg - abs_sum / n as f64).abs() < 1e-9);
    assert!((r.frac_within_15 - within as f64 / n as f64).abs() < 1e-12);
    // the bins CSV holds the same counts
    let csv = heading::bins_csv(std::slice::from_ref(&r));
    let from_csv: Vec<usize> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(3).unwrap().parse().unwrap())
        .collect();
    assert_eq!(from_csv, counts);
    // random commands are seeded
    let rc = heading::HeadingConfig {
        segments: 3,
        segment_s: 1.0,
        seed: 5,
        ..Default::default()
    };
    assert_eq!(rc.command_script(), rc.command_script());
    let other = heading::HeadingConfig {
        seed: 6,
        ..rc.clone()
    };
    assert_ne!(rc.command_script(), other.command_script());
}

fn replay_json(html: &str) -> serde_json::Value {
    let open = "<script type=\"application/json\" id=\"replay-data\">";
    let a = html.find(open).expect("data block") + open.len();
    let b = a + html[a..].find("</script>").unwrap();
    serde_json::from_str(&html[a..b].replace("<\\/", "</")).unwrap()
}

#[test]
fn replay_page_holds_every_frame_of_the_trace() {
    let p = base();
    let script = replay::default_script();
    let tr = rollout::trace(&p, &script, 0, WorldMode::AsScripted).unwrap();
    let html = replay::html(&p, "tiny </script> base", &script, &tr).unwrap();
    let d = replay_json(&html);
    let frames = tr.iter().filter(|s| !s.failed).count();
    assert!(frames > 100);
    assert_eq!(d["frames"].as_u64().unwrap() as usize, frames);
    for key in [
        "t", "pos", "quat", "cmd", "v", "hips", "knees", "feet", "wheels", "cot",
    ] {
        assert_eq!(d[key].as_array().unwrap().len(), frames, "{key}");
    }
    assert_eq!(d["label"], "tiny </script> base");
    let pos = |k: usize| -> Vec<f64> {
        d["pos"][k]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    };
    for (k, s) in [(0, &tr[0]), (frames - 1, &tr[frames - 1])] {
        for i in 0..3 {
            assert!(
                (pos(k)[i] - s.position[i] as f64).abs() <= 0.6e-4,
                "frame {k}"
            );
        }
        assert!((d["t"][k].as_f64().unwrap() - s.t as f64).abs() < 1e-4);
    }
    assert_eq!(d["hips"][0].as_array().unwrap().len(), 12);
    // offline: nothing is fetched
    for bad in ["http://", "https://", "<link", "src=\""] {
        assert!(!html.contains(bad), "{bad}");
    }
    assert!(html.len() < 600_000, "{} bytes", html.len());
}

#[test]
fn bad_policy_files_are_clean_errors() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("policy.safetensors");
    let bytes = &trained().base;
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let e = skate_analysis::load_policy(&path).err().unwrap();
    assert!(matches!(e, AnalysisError::BadPolicy { .. }), "{e}");
    assert!(
        e.to_string().contains("policy.safetensors") && e.to_string().contains("truncated"),
        "{e}"
    );
    std::fs::write(&path, b"").unwrap();
    let e = skate_analysis::load_policy(&path).err().unwrap();
    assert!(matches!(e, AnalysisError::EmptyPolicy { .. }), "{e}");
    let e = skate_analysis::load_policy(dir.path().join("nope.safetensors"))
        .err()
        .unwrap();
    assert!(
        matches!(e, AnalysisError::MissingPolicy { .. }) && e.to_string().contains("nope"),
        "{e}"
    );
    std::fs::write(&path, bytes).unwrap();
    let lp = skate_analysis::load_labeled(&format!("human={}", path.display())).unwrap();
    assert_eq!(lp.label, "human");
    // bad settings
    let e = dircot::run_one(
        &base(),
        "x",
        &dircot::DirCotConfig {
            step_deg: 0.0,
            ..Default::default()
        },
    )
    .err()
    .unwrap();
    assert!(matches!(e, AnalysisError::Invalid(_)));
    let bad = dir.path().join("s.toml");
    std::fs::write(&bad, "segments = []\n").unwrap();
    assert!(matches!(
        skate_analysis::load_script(&bad),
        Err(AnalysisError::BadScript { .. })
    ));
}

#[test]
fn falls_are_nan_and_marked_never_a_panic() {
    // a robot that "falls" at its first step: the trunk is always below the minimum height
    let mut p = base();
    p.config.env.terminations.min_height = 5.0;
    let cfg = dircot::DirCotConfig {
        step_deg: 120.0,
        spin_up_s: 0.2,
        measure_s: 0.2,
        parallel: false,
        ..Default::default()
    };
    let rows = dircot::run_one(&p, "faller", &cfg).unwrap();
    assert_eq!(rows.len(), 3);
    for r in &rows {
        assert!(r.fell && r.cot.is_nan() && r.fell_at_s.is_some());
    }
    let csv = dircot::csv(&rows);
    assert!(
        csv.lines()
            .skip(1)
            .all(|l| l.contains(",NaN,") && l.contains(",true,")),
        "{csv}"
    );
    let json = serde_json::to_string(&rows).unwrap();
    assert!(json.contains("\"cot\":null"), "{json}");
    let svg = dircot::polar_svg(&rows, &cfg);
    assert!(svg.contains("fell (no CoT)"));
    let png = skate_analysis::plot::svg_to_png(&svg, 1.0).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let (r, s) = stop::run_one(&p, "faller", &stop::StopConfig::default()).unwrap();
    assert!(r.fell && !r.stopped && r.stop_time_s.is_none());
    assert_eq!(r.outcome, "fell before stopping");
    stop::svg(&[(r, s)], &stop::StopConfig::default());
    let h = heading::run_one(
        &p,
        "faller",
        &heading::HeadingConfig {
            segments: 1,
            segment_s: 0.5,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(h.fell && h.qualifying == 0 && h.mean_abs_deg.is_nan());
    heading::svg(&[h], &heading::HeadingConfig::default());
    let script = replay::default_script();
    let tr = rollout::trace(&p, &script, 0, WorldMode::AsScripted).unwrap();
    assert_eq!(tr.len(), 1);
    // the re-rotating loop of World Frame policies also ends at the fall, like run_script
    let mut wp = world();
    wp.config.env.terminations.min_height = 5.0;
    let wt = rollout::trace(&wp, &script, 0, WorldMode::HoldBody).unwrap();
    assert!(wt.len() == 1 && wt[0].failed);
    let d = replay_json(&replay::html(&p, "faller", &script, &tr).unwrap());
    assert_eq!(d["frames"], 0);
    assert!(d["fell_at"].as_f64().is_some());
}

#[test]
fn trial_artifacts_are_a_replay_and_a_polar_svg_in_seconds() {
    let p = base();
    let t0 = std::time::Instant::now();
    let a = skate_analysis::trial_artifacts(&p, "trial 3").unwrap();
    let secs = t0.elapsed().as_secs_f64();
    eprintln!("trial_artifacts: {secs:.2} s");
    assert_eq!(a.len(), 2);
    assert_eq!(a[0].0, "replay");
    assert_eq!(a[0].1, "text/html; charset=utf-8");
    assert_eq!(a[1].0, "dircot");
    assert_eq!(a[1].1, "image/svg+xml");
    let html = String::from_utf8(a[0].2.clone()).unwrap();
    assert!(replay_json(&html)["frames"].as_u64().unwrap() > 0);
    let svg = String::from_utf8(a[1].2.clone()).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("trial 3"));
    skate_analysis::plot::svg_to_png(&svg, 1.0).unwrap();
    assert!(secs < 30.0, "{secs} s");
}

#[test]
fn pngs_render_with_and_without_fonts() {
    let rows = dircot::run_one(
        &base(),
        "base",
        &dircot::DirCotConfig {
            step_deg: 120.0,
            spin_up_s: 0.2,
            measure_s: 0.2,
            parallel: false,
            ..Default::default()
        },
    )
    .unwrap();
    let svg = dircot::polar_svg(&rows, &dircot::DirCotConfig::default());
    let with = skate_analysis::plot::svg_to_png(&svg, 1.0).unwrap();
    let empty = std::sync::Arc::new(resvg::usvg::fontdb::Database::new());
    let without = skate_analysis::plot::svg_to_png_with(&svg, 1.0, empty).unwrap();
    for png in [&with, &without] {
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        // IHDR: width and height of the 1x figure
        let w = u32::from_be_bytes(png[16..20].try_into().unwrap());
        let h = u32::from_be_bytes(png[20..24].try_into().unwrap());
        assert_eq!((w, h), (820, 640));
    }
    if std::path::Path::new("/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf").exists() {
        // the text is drawn: more ink, a bigger file
        assert!(
            with.len() > without.len() + 1000,
            "{} vs {}",
            with.len(),
            without.len()
        );
    }
}

#[test]
fn the_cli_writes_what_it_says() {
    let dir = tempfile::tempdir().unwrap();
    let policy = dir.path().join("policy.safetensors");
    std::fs::write(&policy, &trained().base).unwrap();
    let exe = env!("CARGO_BIN_EXE_skate-analyze");
    let out = dir.path().join("dircot");
    let o = std::process::Command::new(exe)
        .args([
            "--threads",
            "1",
            "dircot",
            "--step-deg",
            "180",
            "--spin-up",
            "0.2",
            "--measure",
            "0.2",
            "--out",
        ])
        .arg(&out)
        .arg("--policy")
        .arg(format!("psi=0.35={}", policy.display()))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8(o.stdout).unwrap();
    for f in ["dircot.csv", "dircot.json", "dircot.svg", "dircot.png"] {
        assert!(out.join(f).exists() && stdout.contains(f), "{f}: {stdout}");
    }
    let csv = std::fs::read_to_string(out.join("dircot.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3);
    assert!(
        csv.lines().nth(1).unwrap().starts_with("0,psi=0.35,"),
        "{csv}"
    );
    let html = dir.path().join("r/replay.html");
    let o = std::process::Command::new(exe)
        .args(["replay", "--policy"])
        .arg(&policy)
        .arg("--out")
        .arg(&html)
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(
        std::fs::read_to_string(&html)
            .unwrap()
            .contains("replay-data")
    );
    // a truncated policy: a non-zero exit with a message naming the file
    let bad = dir.path().join("bad.safetensors");
    std::fs::write(&bad, &trained().base[..100]).unwrap();
    let o = std::process::Command::new(exe)
        .env("RUST_BACKTRACE", "0")
        .args(["stop", "--out"])
        .arg(dir.path().join("s"))
        .arg("--policy")
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("bad.safetensors") && err.contains("truncated"),
        "{err}"
    );
}

#[test]
fn checkpoints_are_evaluated_as_skate_train_eval_does_and_bad_files_are_named() {
    use skate_analysis::checkpoints;
    let wheels = DesignSpec::Wheels {
        space: DesignSpace::OneD,
        params: vec![0.35],
    };
    let mut cfg = tiny(wheels, CommandFrame::Base, 5);
    cfg.checkpoint_every = 1;
    let dir = tempfile::tempdir().unwrap();
    skate_trainer::train(&cfg, dir.path(), &mut |_| ControlFlow::Continue(())).unwrap();
    let all = checkpoints::list(dir.path()).unwrap();
    let iters: Vec<u64> = all.iter().map(|c| c.0).collect();
    assert_eq!(iters, vec![1, 2, 3]);
    let s = checkpoints::EvalSettings {
        episodes: 4,
        steps: 60,
        seeds: vec![9],
        average: 0,
    };
    let rows: Vec<_> = all
        .iter()
        .map(|(it, _)| {
            checkpoints::evaluate("tiny", *it, &checkpoints::window(&all, *it, 0), &s).unwrap()
        })
        .collect();
    for (r, (it, p)) in rows.iter().zip(&all) {
        assert_eq!(r.env_steps, it * 16 * 8);
        assert_eq!(r.averaged, vec![*it]);
        let direct =
            skate_trainer::eval::evaluate_random(&Policy::load(p).unwrap(), 4, 60, 9).unwrap();
        assert_eq!(r.lin_vel_error, direct.lin_vel_error);
        assert_eq!(r.yaw_rate_error, direct.yaw_rate_error);
        assert_eq!(r.falls, direct.falls);
        assert_eq!(r.episodes, direct.episodes);
        // 60 steps never reach 2 s after a command change: no settled part
        assert!(r.lin_vel_error_settled.is_nan());
    }
    // the policies differ from one iteration to the next, so the rows do too
    assert_ne!(rows[0].lin_vel_error, rows[2].lin_vel_error);
    let csv = checkpoints::csv(&rows);
    assert_eq!(csv.lines().count(), 4);
    assert!(csv.lines().nth(1).unwrap().starts_with("tiny,1,128,"));
    assert!(checkpoints::svg(&rows).contains("target 0.2 m/s"));
    // the run's own wall clock, one entry per iteration, rising
    let wall = checkpoints::wall_clock(dir.path()).unwrap();
    assert_eq!(wall.len(), 3);
    assert!(wall[&1] > 0.0 && wall[&1] < wall[&2] && wall[&2] < wall[&3]);
    assert!(
        checkpoints::wall_clock(&dir.path().join("nowhere"))
            .unwrap()
            .is_empty()
    );

    // two seeds pooled: the mean of the two step means, the falls and episodes added
    let two = checkpoints::EvalSettings {
        seeds: vec![9, 10],
        ..s.clone()
    };
    let (it3, p3) = &all[2];
    let pooled = checkpoints::evaluate("tiny", *it3, &all[2..], &two).unwrap();
    let policy3 = Policy::load(p3).unwrap();
    let a = skate_trainer::eval::evaluate_random(&policy3, 4, 60, 9).unwrap();
    let b = skate_trainer::eval::evaluate_random(&policy3, 4, 60, 10).unwrap();
    assert!((pooled.lin_vel_error - (a.lin_vel_error + b.lin_vel_error) / 2.0).abs() < 1e-12);
    assert!((pooled.yaw_rate_error - (a.yaw_rate_error + b.yaw_rate_error) / 2.0).abs() < 1e-12);
    assert_eq!(pooled.falls, a.falls + b.falls);
    assert_eq!(pooled.episodes, a.episodes + b.episodes);
    assert_ne!(
        pooled.lin_vel_error, a.lin_vel_error,
        "the second seed counts"
    );

    // averaging: at iteration 3 with a window of 1 iteration, the mean actor of checkpoints 2
    // and 3, exactly as `skate-train average` writes it
    let win = checkpoints::window(&all, 3, 1);
    assert_eq!(win.iter().map(|w| w.0).collect::<Vec<_>>(), vec![2, 3]);
    let avg = checkpoints::evaluate("tiny", 3, &win, &s).unwrap();
    assert_eq!(avg.averaged, vec![2, 3]);
    let written = dir.path().join("avg.safetensors");
    skate_trainer::average_checkpoints(&win, &written).unwrap();
    let direct =
        skate_trainer::eval::evaluate_random(&Policy::load(&written).unwrap(), 4, 60, 9).unwrap();
    assert_eq!(avg.lin_vel_error, direct.lin_vel_error);
    assert_ne!(
        avg.lin_vel_error, rows[2].lin_vel_error,
        "the average is not the last iterate"
    );
    // a window that does not end at the iteration asked for, or is empty, or no seed: errors
    let e = checkpoints::evaluate("tiny", 3, &all[..2], &s)
        .err()
        .unwrap();
    assert!(e.to_string().contains("not 3"), "{e}");
    assert!(checkpoints::evaluate("tiny", 3, &[], &s).is_err());
    let none = checkpoints::EvalSettings {
        seeds: vec![],
        ..s.clone()
    };
    assert!(checkpoints::evaluate("tiny", 3, &all[2..], &none).is_err());
    // a checkpoint renamed to another iteration, and a truncated one: errors naming the file
    let wrong = p3.with_file_name("iter_000007.safetensors");
    std::fs::copy(p3, &wrong).unwrap();
    let renamed = [(7, wrong.clone())];
    let e = checkpoints::evaluate("tiny", 7, &renamed, &s)
        .err()
        .unwrap();
    assert!(e.to_string().contains("holds iteration 3"), "{e}");
    let bytes = std::fs::read(p3).unwrap();
    std::fs::write(&wrong, &bytes[..bytes.len() / 2]).unwrap();
    let e = checkpoints::evaluate("tiny", 7, &renamed, &s)
        .err()
        .unwrap();
    assert!(e.to_string().contains("iter_000007"), "{e}");
}

#[test]
fn axes_means_are_the_rollouts_and_the_gain_is_their_slope() {
    use skate_analysis::LabeledPolicy;
    use skate_analysis::axes::{self, AxesConfig, Axis};
    use skate_sim::SkateEnv;
    use skate_sim::world::Vec3;

    let cfg = AxesConfig {
        episodes: 3,
        seconds: 1.0,
        settle_s: 0.5,
        levels: vec![-1.0, 0.5],
        seed: 4,
    };
    let mut compared = 0;
    for p in [base(), world()] {
        let frame = p.config.env.command_frame;
        let max = p.config.env.commands.lin_vel_max as f64;
        let got = axes::run_level(&p, Axis::Vx, 0.5 * max, &cfg).unwrap();
        assert_eq!(got.len(), 3);
        // each environment again, alone, from its own stream
        let mut env_cfg = p.config.env.clone();
        let dt = env_cfg.sim.policy_dt();
        let steps = (1.0 / dt).round() as usize;
        let settle = (0.5 / dt).round() as usize;
        env_cfg.terminations.episode_steps = steps + 2;
        env_cfg.commands.resample_steps = usize::MAX / 2;
        env_cfg.reset.random_initial_step = false;
        let robot = p.config.robot().unwrap();
        let feet = p.config.design.feet().unwrap();
        let cmd = [(0.5 * max) as f32, 0.0, 0.0];
        for (i, g) in got.iter().enumerate() {
            let mut e = SkateEnv::new(&robot, &env_cfg, feet, 4, i as u64).unwrap();
            let mut obs = vec![0.0; env_cfg.obs_dim()];
            let (mut sum, mut err, mut n, mut fell) = (0.0f64, 0.0f64, 0usize, false);
            for k in 0..steps {
                e.set_command(cmd);
                e.observe(&mut obs);
                let a = p.act(&obs).unwrap();
                if e.step(&a).failed {
                    fell = true;
                    break;
                }
                if k >= settle {
                    let b = e.world().base();
                    let v: Vec3 = match frame {
                        CommandFrame::Base => b.rotation.inverse() * b.linvel,
                        CommandFrame::World => b.linvel,
                    };
                    sum += v.x as f64;
                    err += (v.x as f64 - 0.5 * max).abs();
                    n += 1;
                }
            }
            match g {
                None => assert!(fell, "env {i} reported fallen"),
                Some((a, e_abs, _)) => {
                    assert!(!fell, "env {i}");
                    let (m, me) = (sum / n as f64, err / n as f64);
                    assert!(
                        (a - m).abs() < 1e-3 * (1.0 + m.abs()),
                        "env {i}: {a} vs {m}"
                    );
                    assert!(
                        (e_abs - me).abs() < 1e-3 * (1.0 + me),
                        "env {i}: {e_abs} vs {me}"
                    );
                    compared += 1;
                }
            }
        }
    }

    assert!(compared > 0, "every environment fell: nothing was compared");

    // the report: one row per axis and level, the gain the slope of its measured points
    let lp = LabeledPolicy {
        label: "tiny".into(),
        policy: base(),
    };
    let r = axes::run(std::slice::from_ref(&lp), &cfg).unwrap();
    assert_eq!(r.levels.len(), 3 * 2);
    assert_eq!(r.axes.len(), 3);
    for a in &r.axes {
        let per_env: Vec<(f64, f64)> = cfg
            .levels
            .iter()
            .flat_map(|f| {
                let c = f * a.max_command;
                axes::run_level(&lp.policy, a.axis, c, &cfg)
                    .unwrap()
                    .into_iter()
                    .flatten()
                    .map(move |m| (c, m.0))
            })
            .collect();
        let sxy: f64 = per_env.iter().map(|(x, y)| x * y).sum();
        let sxx: f64 = per_env.iter().map(|(x, _)| x * x).sum();
        assert_eq!(a.measured, per_env.len());
        if a.measured > 0 {
            assert!(
                (a.gain - sxy / sxx).abs() < 1e-9,
                "{} {}",
                a.gain,
                sxy / sxx
            );
        }
    }
    assert!(axes::levels_csv(&r).lines().count() == 7);
    assert!(axes::svg(&r).contains("yaw_rate commanded alone"));

    // a perfect tracker has gain 1 and no spread; nothing measured is NaN, not a number
    let (g, se) = axes::gain(&[(1.0, 1.0), (-0.5, -0.5), (0.25, 0.25)]);
    assert!((g - 1.0).abs() < 1e-12 && se.abs() < 1e-12);
    assert!(axes::gain(&[]).0.is_nan());

    // bad settings are clean errors
    for bad in [
        AxesConfig {
            episodes: 0,
            ..cfg.clone()
        },
        AxesConfig {
            settle_s: 1.0,
            ..cfg.clone()
        },
        AxesConfig {
            levels: vec![0.0],
            ..cfg.clone()
        },
        AxesConfig {
            levels: vec![1.5],
            ..cfg.clone()
        },
        AxesConfig {
            seconds: f32::NAN,
            ..cfg.clone()
        },
    ] {
        assert!(matches!(
            axes::run(std::slice::from_ref(&lp), &bad),
            Err(AnalysisError::Invalid(_))
        ));
    }
}

#[test]
fn stop_groups_pool_seeds_and_the_ratio_is_of_their_means() {
    let (_, tr) = run_script(&base(), &stop::StopConfig::default().script(), 0).unwrap();
    let (template, _) = stop::analyze(&tr, "x", CommandFrame::Base, &stop::StopConfig::default());
    let with = |label: &str, t: Option<f64>| stop::StopResult {
        policy: label.into(),
        stopped: t.is_some(),
        stop_time_s: t,
        stop_distance_m: t.map(|t| 2.0 * t),
        yaw_change_at_stop_deg: t.map(|t| -10.0 * t),
        slip_to_stop_m: t.map(|t| t / 2.0),
        ..template.clone()
    };
    let rs = vec![
        with("base/s1", Some(0.6)),
        with("world/s1", Some(0.3)),
        with("base/s2", Some(0.8)),
        with("world/s2", Some(0.5)),
        with("base/s3", Some(0.7)),
        with("world/s3", None),
        with("lone", Some(1.0)),
    ];
    let g = stop::groups(&rs);
    let names: Vec<&str> = g.iter().map(|x| x.group.as_str()).collect();
    assert_eq!(names, ["base", "world", "lone"]);
    let b = &g[0];
    assert_eq!((b.policies, b.stopped), (3, 3));
    assert!((b.stop_time_s.unwrap() - 0.7).abs() < 1e-12);
    // sd 0.1 over 3 runs: half-width t(0.975, 2) * 0.1 / sqrt 3
    let h = 4.303 * 0.1 / 3f64.sqrt();
    let (lo, hi) = b.stop_time_ci.unwrap();
    assert!((lo - (0.7 - h)).abs() < 1e-9 && (hi - (0.7 + h)).abs() < 1e-9);
    assert!((b.abs_yaw_change_deg.unwrap() - 7.0).abs() < 1e-9);
    assert!((b.slip_to_stop_m.unwrap() - 0.35).abs() < 1e-12);
    // a policy that did not stop is counted, not averaged in
    assert_eq!((g[1].policies, g[1].stopped), (3, 2));
    assert!((g[1].stop_time_s.unwrap() - 0.4).abs() < 1e-12);
    assert!(g[2].stop_time_ci.is_none(), "one run has no interval");
    let r = stop::ratio(&rs, "world", "base").unwrap();
    assert!((r.ratio - 0.4 / 0.7).abs() < 1e-12);
    assert!(r.ci.0 < r.ratio && r.ratio < r.ci.1);
    // too few stops in a group: no ratio, not a number
    assert!(stop::ratio(&rs, "lone", "base").is_none());
    assert!(stop::ratio(&rs, "nobody", "base").is_none());
}

#[test]
fn dircot_groups_pool_seeds_and_compare_direction_by_direction() {
    use skate_analysis::dircot::DirCotRow;
    use skate_analysis::dirgroups;
    let row = |policy: &str, deg: f64, cot: f64| DirCotRow {
        direction_deg: deg,
        policy: policy.into(),
        cot,
        speed: 1.4,
        v_along: 1.4,
        lin_err: 0.1,
        heading_offset_deg: 0.0,
        fell: cot.is_nan(),
        fell_at_s: cot.is_nan().then_some(1.0),
        measured_steps: 200,
        frame: "base",
    };
    let mut rows = Vec::new();
    // direction 0: skate clearly cheaper; 90: overlapping; 180: walking cheaper;
    // 270: one skating seed fell, leaving one: too few seeds
    for (k, (s, w)) in [(2.0, 3.0), (2.1, 3.1), (1.9, 2.9)].iter().enumerate() {
        rows.push(row(&format!("skate/s{k}"), 0.0, *s));
        rows.push(row(&format!("walk/s{k}"), 0.0, *w));
    }
    for (k, (s, w)) in [(2.0, 2.1), (2.6, 1.9), (2.2, 2.4)].iter().enumerate() {
        rows.push(row(&format!("skate/s{k}"), 90.0, *s));
        rows.push(row(&format!("walk/s{k}"), 90.0, *w));
    }
    for (k, (s, w)) in [(3.0, 2.0), (3.1, 2.1), (2.9, 1.9)].iter().enumerate() {
        rows.push(row(&format!("skate/s{k}"), 180.0, *s));
        rows.push(row(&format!("walk/s{k}"), 180.0, *w));
    }
    for (k, (s, w)) in [(f64::NAN, 2.0), (f64::NAN, 2.1), (2.5, 1.9)]
        .iter()
        .enumerate()
    {
        rows.push(row(&format!("skate/s{k}"), 270.0, *s));
        rows.push(row(&format!("walk/s{k}"), 270.0, *w));
    }
    let g = dirgroups::groups(&rows);
    assert_eq!(g.len(), 2 * 4);
    let s0 = g
        .iter()
        .find(|r| r.group == "skate" && r.direction_deg == 0.0)
        .unwrap();
    assert_eq!((s0.policies, s0.measured), (3, 3));
    assert!((s0.cot - 2.0).abs() < 1e-12);
    let h = 4.303 * 0.1 / 3f64.sqrt();
    assert!((s0.ci_high - 2.0 - h).abs() < 1e-9 && (2.0 - s0.ci_low - h).abs() < 1e-9);
    let s270 = g
        .iter()
        .find(|r| r.group == "skate" && r.direction_deg == 270.0)
        .unwrap();
    assert_eq!(s270.measured, 1, "the falls are left out");
    assert!(s270.cot.is_nan(), "one seed has no interval, so no band");

    let c = dirgroups::compare(&rows, "skate", "walk");
    assert_eq!(c.directions, 4);
    assert_eq!((c.a_cheaper, c.b_cheaper, c.unresolved), (1, 1, 2));
    assert_eq!(c.a_cheaper_at, vec![0.0]);
    let verdicts: Vec<&str> = c.rows.iter().map(|r| r.verdict.as_str()).collect();
    assert_eq!(
        verdicts,
        [
            "skate cheaper",
            "not resolved",
            "walk cheaper",
            "too few seeds"
        ]
    );
    assert!((c.rows[0].diff + 1.0).abs() < 1e-12);
    assert!(dirgroups::compare_csv(&c).lines().count() == 5);
    assert!(dirgroups::svg(&g, &dircot::DirCotConfig::default()).contains("skate (3 seeds)"));
}
