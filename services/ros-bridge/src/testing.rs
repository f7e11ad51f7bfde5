//! Real ROS processes for tests: Debian's rosmaster on a free loopback port and the rospy
//! stand-in for GMapping and move_base (`tests/ros1_standin.py`), or the ROS 2 robot over
//! rmw_zenoh on rclpy's wheels (`tests/ros2_standin.py`); killed when dropped (and if the test
//! process dies first).

use std::{
    io::{BufRead, BufReader},
    net::TcpStream,
    os::unix::process::CommandExt,
    path::{Path, PathBuf},
    process::{Child, Command, Stdio},
    sync::mpsc,
    time::{Duration, Instant},
};

/// Debian's own interpreter: rospy imports only there.
pub const PYTHON: &str = "/usr/bin/python3";
pub const ROSMASTER: &str = "/usr/bin/rosmaster";

/// The rospy node that stands in for GMapping and move_base (see its docstring for options).
pub fn standin_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ros1_standin.py")
}

/// A child process, killed and reaped when dropped.
pub struct Running {
    pub name: &'static str,
    pub child: Child,
}

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Spawns `command`; the child gets SIGKILL if the thread that started it dies.
pub fn spawn(name: &'static str, command: &mut Command) -> std::io::Result<Running> {
    // SAFETY: only an async-signal-safe prctl runs between fork and exec.
    unsafe {
        command.pre_exec(|| {
            nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGKILL)
                .map_err(std::io::Error::from)
        });
    }
    Ok(Running {
        name,
        child: command.spawn()?,
    })
}

/// The environment a ROS node on loopback needs.
pub fn ros_env(command: &mut Command, master_uri: &str, log_dir: &Path) {
    command
        .env("ROS_MASTER_URI", master_uri)
        .env("ROS_IP", "127.0.0.1")
        .env_remove("ROS_HOSTNAME")
        .env("ROS_HOME", log_dir)
        .env("ROS_LOG_DIR", log_dir);
}

/// A rosmaster and the stand-in, running.
pub struct RosGraph {
    pub master_uri: String,
    pub standin: Running,
    pub master: Running,
}

#[derive(Debug, thiserror::Error)]
pub enum GraphError {
    #[error(
        "{0} is missing: install python3-rosmaster python3-rospy python3-actionlib and the \
             python3-*-msgs packages (.ci/run does)"
    )]
    Missing(&'static str),
    #[error("cannot start {0}: {1}")]
    Spawn(&'static str, std::io::Error),
    #[error("{0} did not come up within {1:?}")]
    Timeout(&'static str, Duration),
}

/// Starts a rosmaster on a free loopback port, then the stand-in with `standin_args`, and
/// waits (up to `timeout` each) until the master listens and the stand-in prints READY. ROS
/// logs go to `log_dir`.
pub fn start_ros(
    standin_args: &[&str],
    log_dir: &Path,
    timeout: Duration,
) -> Result<RosGraph, GraphError> {
    if !Path::new(ROSMASTER).exists() {
        return Err(GraphError::Missing(ROSMASTER));
    }
    let port = tapmap_runtime::testing::free_loopback_port();
    let master_uri = format!("http://127.0.0.1:{port}");
    let master = start_master(port, &master_uri, log_dir, timeout)?;
    let standin = start_standin(standin_args, &master_uri, log_dir, timeout)?;
    Ok(RosGraph {
        master_uri,
        standin,
        master,
    })
}

impl RosGraph {
    /// Kills the rosmaster and the stand-in and starts both again, the master on the same
    /// port: a robot whose roscore was restarted (and its nodes respawned).
    pub fn restart(
        &mut self,
        standin_args: &[&str],
        log_dir: &Path,
        timeout: Duration,
    ) -> Result<(), GraphError> {
        let port: u16 = self
            .master_uri
            .rsplit(':')
            .next()
            .and_then(|port| port.parse().ok())
            .ok_or(GraphError::Timeout("rosmaster", timeout))?;
        for running in [&mut self.standin, &mut self.master] {
            let _ = running.child.kill();
            let _ = running.child.wait();
        }
        self.master = start_master(port, &self.master_uri, log_dir, timeout)?;
        self.standin = start_standin(standin_args, &self.master_uri, log_dir, timeout)?;
        Ok(())
    }
}

fn start_master(
    port: u16,
    master_uri: &str,
    log_dir: &Path,
    timeout: Duration,
) -> Result<Running, GraphError> {
    let mut master_command = Command::new(PYTHON);
    master_command
        .args([ROSMASTER, "--core", "-p", &port.to_string(), "-w", "3"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    ros_env(&mut master_command, master_uri, log_dir);
    let master =
        spawn("rosmaster", &mut master_command).map_err(|e| GraphError::Spawn("rosmaster", e))?;
    let started = Instant::now();
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        if started.elapsed() > timeout {
            return Err(GraphError::Timeout("rosmaster", timeout));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(master)
}

fn start_standin(
    standin_args: &[&str],
    master_uri: &str,
    log_dir: &Path,
    timeout: Duration,
) -> Result<Running, GraphError> {
    let mut standin_command = Command::new(PYTHON);
    standin_command
        .arg(standin_script())
        .args(standin_args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    ros_env(&mut standin_command, master_uri, log_dir);
    let mut standin =
        spawn("stand-in", &mut standin_command).map_err(|e| GraphError::Spawn("stand-in", e))?;
    let Some(stdout) = standin.child.stdout.take() else {
        return Err(GraphError::Timeout("stand-in", timeout));
    };
    let (ready_tx, ready_rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if line.trim() == "READY" {
                let _ = ready_tx.send(());
            }
        }
    });
    ready_rx
        .recv_timeout(timeout)
        .map_err(|_| GraphError::Timeout("the GMapping / move_base stand-in", timeout))?;
    Ok(standin)
}

/// The Python with ROS 2 Jazzy's rclpy and message wheels, eclipse-zenoh and rosbags (`./test`
/// makes the venv `target/ros2-venv`; `TAPMAP_ROS2_PYTHON` names another).
pub fn ros2_python() -> PathBuf {
    std::env::var_os("TAPMAP_ROS2_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/ros2-venv/bin/python")
        })
}

/// The ROS 2 robot standing in for slam_toolbox, Nav2 and the drivers over rmw_zenoh (see its
/// docstring for options).
pub fn ros2_standin_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ros2_standin.py")
}

/// Starts the ROS 2 stand-in, a client of the Zenoh router at `endpoint` (the robot's
/// rmw_zenohd), with `standin_args`, and waits up to `timeout` for its `{"ready": true}`.
pub fn start_ros2_standin(
    endpoint: &str,
    standin_args: &[&str],
    timeout: Duration,
) -> Result<Running, GraphError> {
    let python = ros2_python();
    if !python.exists() {
        return Err(GraphError::Missing(
            "the ROS 2 venv target/ros2-venv (./test --deps-only makes it)",
        ));
    }
    let mut command = Command::new(python);
    command
        .arg(ros2_standin_script())
        .args(["--connect", endpoint])
        .args(standin_args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    let mut standin = spawn("ROS 2 stand-in", &mut command)
        .map_err(|e| GraphError::Spawn("ROS 2 stand-in", e))?;
    let Some(stdout) = standin.child.stdout.take() else {
        return Err(GraphError::Timeout("ROS 2 stand-in", timeout));
    };
    let (ready_tx, ready_rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if line.contains("\"ready\": true") {
                let _ = ready_tx.send(());
            }
        }
    });
    ready_rx
        .recv_timeout(timeout)
        .map_err(|_| GraphError::Timeout("the ROS 2 stand-in", timeout))?;
    Ok(standin)
}
