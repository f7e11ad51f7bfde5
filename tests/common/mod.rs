//! What the end-to-end tests share.

use std::{
    path::{Path, PathBuf},
    process::{Child, Command, Stdio},
    time::{Duration, Instant},
};

use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;

pub mod ros;

/// A `tapmap` process a test started: SIGTERMed (then killed) when dropped, so it and its
/// children are stopped even when the test fails.
pub struct Stopped(pub Child);

impl Stopped {
    /// Waits for the process to exit; true when it succeeded. Panics after `timeout`.
    pub fn wait_success(&mut self, timeout: Duration) -> bool {
        self.wait(timeout).success()
    }

    /// SIGTERM (what Ctrl-C does) and wait for the exit. Panics after `timeout`.
    pub fn stop(mut self, timeout: Duration) -> std::process::ExitStatus {
        let _ = kill(Pid::from_raw(self.0.id() as i32), Signal::SIGTERM);
        self.wait(timeout)
    }

    fn wait(&mut self, timeout: Duration) -> std::process::ExitStatus {
        let deadline = Instant::now() + timeout;
        loop {
            if let Ok(Some(status)) = self.0.try_wait() {
                return status;
            }
            assert!(
                Instant::now() < deadline,
                "the process did not end within {timeout:?}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Stopped {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = kill(Pid::from_raw(self.0.id() as i32), Signal::SIGTERM);
            let deadline = Instant::now() + Duration::from_secs(20);
            while Instant::now() < deadline {
                if let Ok(Some(_)) = self.0.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The shipped profile `name`, with `edits` (text replacements) applied, written into `dir`.
pub fn profile(dir: &Path, name: &str, edits: &[(&str, String)]) -> PathBuf {
    let mut text = std::fs::read_to_string(repo().join("deploy").join(name)).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "{name} no longer holds {from:?}");
        text = text.replace(from, to);
    }
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// `tapmap up --profile PROFILE FLAGS` in `dir`, its output in `dir/log`.
pub fn up(dir: &Path, profile: &Path, flags: &[String], log: &str) -> Stopped {
    up_with_env(dir, profile, flags, log, &[])
}

/// As [`up`], with extra environment variables.
pub fn up_with_env(
    dir: &Path,
    profile: &Path,
    flags: &[String],
    log: &str,
    env: &[(&str, &str)],
) -> Stopped {
    let log = std::fs::File::create(dir.join(log)).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_tapmap"))
        .arg("up")
        .arg("--profile")
        .arg(profile)
        .args(flags)
        .current_dir(dir)
        .env("RUST_LOG", "info")
        .envs(env.iter().copied())
        .stdin(Stdio::null())
        .stdout(log.try_clone().unwrap())
        .stderr(log)
        .spawn()
        .expect("tapmap up starts");
    Stopped(child)
}

/// A client session with one of the shipped logins.
pub async fn login(dir: &Path, file: &str, endpoint: &str) -> zenoh::Session {
    let mut config = zenoh::Config::from_file(dir.join("deploy/zenoh").join(file)).unwrap();
    config
        .insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]"))
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        match zenoh::open(config.clone()).await {
            Ok(session) => return session,
            Err(err) if Instant::now() > deadline => panic!("cannot log in with {file}: {err}"),
            Err(_) => tokio::time::sleep(Duration::from_millis(200)).await,
        }
    }
}

/// Polls `probe` every 200 ms until it gives a value; panics after `timeout`.
pub async fn wait_for<T>(
    what: &str,
    timeout: Duration,
    mut probe: impl AsyncFnMut() -> Option<T>,
) -> T {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(value) = probe().await {
            return value;
        }
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// The shipped Zenoh router and login files, copied to `dir/deploy/zenoh` (where the profiles
/// name them, relative to the launcher's working directory).
pub fn copy_zenoh_files(dir: &Path) {
    std::fs::create_dir_all(dir.join("deploy/zenoh")).unwrap();
    for entry in std::fs::read_dir(repo().join("deploy/zenoh")).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(
            entry.path(),
            dir.join("deploy/zenoh").join(entry.file_name()),
        )
        .unwrap();
    }
}

/// The pid `service` reports on its status key, once it is alive and answering (and, with
/// `not`, once it is another process than that one). Panics after `timeout`.
pub async fn service_pid(
    session: &zenoh::Session,
    keys: &tapmap_schemas::Keys,
    service: &str,
    not: Option<u32>,
    timeout: Duration,
) -> u32 {
    let deadline = Instant::now() + timeout;
    loop {
        if let Ok(status) = tapmap_runtime::typed::get::<tapmap_schemas::ServiceStatus>(
            session,
            &keys.status(service).unwrap(),
            Duration::from_secs(2),
        )
        .await
        {
            if Some(status.pid) != not {
                return status.pid;
            }
        }
        assert!(Instant::now() < deadline, "no (new) {service} came up");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// A client of the router at `endpoint`, once it answers. Panics after `timeout`.
pub async fn connect(endpoint: &str, timeout: Duration) -> zenoh::Session {
    let deadline = Instant::now() + timeout;
    loop {
        match tapmap_runtime::testing::loopback_client(endpoint).await {
            Ok(session) => return session,
            Err(_) if Instant::now() < deadline => {
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            Err(err) => panic!("router never came up: {err}"),
        }
    }
}

/// The JSON a `tapmap … --json` command printed; panics with its stderr when it failed.
pub fn json_output(output: &std::process::Output) -> serde_json::Value {
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout).expect("the command printed JSON")
}
