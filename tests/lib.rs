//! Helpers for the system tests: finding the tools a test needs (and failing with the command
//! that installs them), and driving a docker compose project that is torn down afterwards.
//!
//! These tests need a Docker engine with compose (`docker-compose` or `docker compose`) and the
//! build stage's base image, `kubernetes-validate` and `schemathesis` (PyPI). `.ci/run` installs
//! them and sets `CI`. Elsewhere a test whose prerequisite is missing is skipped with a line
//! naming what is missing and how to get it ([`prerequisite`]); with `CI` set it fails instead.
//! `SKATE_SKIP_SYSTEM_TESTS=1` skips them all.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// True when the user asked to skip system tests.
pub fn skip_requested(test: &str) -> bool {
    if std::env::var("SKATE_SKIP_SYSTEM_TESTS").is_ok_and(|v| v == "1") {
        eprintln!("SKIPPED {test}: SKATE_SKIP_SYSTEM_TESTS=1");
        true
    } else {
        false
    }
}

/// Whether a system test can run: `available` says whether its prerequisite (`what`) is here.
/// When it is not, the test is skipped with a line on the terminal naming what is missing and
/// how to get it (`hint`), written past libtest's output capture so that a plain
/// `cargo test` shows it; with `CI` set (`.ci/run` sets it) a missing prerequisite fails the
/// test instead, so CI never passes by skipping.
pub fn prerequisite(test: &str, available: bool, what: &str, hint: &str) -> bool {
    if available {
        return true;
    }
    let msg = format!("{test}: {what} is missing; {hint}");
    if std::env::var_os("CI").is_some() {
        panic!("{msg} (CI is set, so a missing prerequisite fails the test)");
    }
    use std::io::Write;
    let _ = writeln!(
        std::io::stderr(),
        "SKIPPED {msg} (without CI set this system test is skipped)"
    );
    false
}

/// Whether `cmd args` runs and exits 0.
pub fn runs(cmd: &str, args: &[&str]) -> bool {
    Command::new(cmd)
        .args(args)
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Runs a command, returning its output; panics with stdout/stderr when it fails.
pub fn run_ok(cmd: &mut Command) -> Output {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    assert!(
        out.status.success(),
        "{cmd:?} failed ({}):\n--- stdout\n{}\n--- stderr\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A compose project of `deploy/compose.yaml` under a unique project name, with its own env
/// file, port and image tag. Dropping it runs `down -v` (volumes included) unless
/// `SKATE_KEEP_COMPOSE=1`.
pub struct Compose {
    pub project: String,
    pub port: u16,
    pub env_file: PathBuf,
    pub image: String,
    pub builder_image: Option<String>,
    pub study: String,
    program: Vec<String>,
    _dir: tempfile::TempDir,
}

impl Compose {
    /// A new project; tokens are written to an env file in a temp dir.
    pub fn new(project: &str, port: u16, study: &str, worker: &str, admin: &str) -> Self {
        let program = if runs("docker-compose", &["version"]) {
            vec!["docker-compose".to_string()]
        } else if runs("docker", &["compose", "version"]) {
            vec!["docker".to_string(), "compose".to_string()]
        } else {
            panic!(
                "docker compose is required: install Debian's docker-compose (apt-get install -y docker-compose) \
                 or the compose plugin (or set SKATE_SKIP_SYSTEM_TESTS=1)"
            )
        };
        let dir = tempfile::tempdir().expect("temp dir");
        let env_file = dir.path().join("skate.env");
        std::fs::write(
            &env_file,
            format!("SKATE_WORKER_TOKEN={worker}\nSKATE_ADMIN_TOKEN={admin}\n"),
        )
        .expect("write env file");
        // No registry here: the build stage's base is made locally by deploy/builder/make-image.sh.
        let builder_image = std::env::var("SKATE_BUILDER_IMAGE").ok().or_else(|| {
            runs("docker", &["image", "inspect", "skate-builder:bookworm"])
                .then(|| "skate-builder:bookworm".to_string())
        });
        Self {
            project: project.to_string(),
            port,
            env_file,
            image: format!("skate:{project}"),
            builder_image,
            study: study.to_string(),
            program,
            _dir: dir,
        }
    }

    /// `docker-compose -f deploy/compose.yaml -p PROJECT ARGS`, with this project's variables.
    pub fn cmd(&self, args: &[&str]) -> Command {
        let mut c = Command::new(&self.program[0]);
        c.args(&self.program[1..])
            .arg("-f")
            .arg(repo_root().join("deploy/compose.yaml"))
            .args(["-p", &self.project])
            .args(args)
            .env("SKATE_ENV_FILE", &self.env_file)
            .env("SKATE_PORT", self.port.to_string())
            .env("SKATE_IMAGE", &self.image)
            .env("SKATE_STUDY", &self.study);
        if let Some(b) = &self.builder_image {
            c.env("SKATE_BUILDER_IMAGE", b);
        }
        c
    }

    pub fn run(&self, args: &[&str]) -> Output {
        run_ok(&mut self.cmd(args))
    }

    /// Container ids of a service (running ones only unless `all`).
    pub fn containers(&self, service: &str, all: bool) -> Vec<String> {
        let mut args = vec!["ps", "-q"];
        if all {
            args.push("-a");
        }
        args.push(service);
        let out = self.run(&args);
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .map(|l| l.trim().to_string())
            .filter(|l| !l.is_empty())
            .collect()
    }

    /// The last lines of every service's log, for failure messages.
    pub fn logs(&self) -> String {
        match self.cmd(&["logs", "--no-color", "--tail", "60"]).output() {
            Ok(o) => String::from_utf8_lossy(&o.stdout).into_owned(),
            Err(e) => format!("(no logs: {e})"),
        }
    }
}

impl Drop for Compose {
    fn drop(&mut self) {
        if std::env::var("SKATE_KEEP_COMPOSE").is_ok_and(|v| v == "1") {
            eprintln!("keeping compose project {}", self.project);
            return;
        }
        let _ = self
            .cmd(&["down", "-v", "--remove-orphans", "-t", "5"])
            .output();
    }
}
