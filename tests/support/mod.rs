//! Helpers shared by the DDS tests of this directory: running a test, a script or a
//! command inside a private network namespace with only loopback (`unshare -n`), so
//! that no discovery traffic can leave the machine.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Set in the environment of a test re-run inside the namespace.
pub const INSIDE: &str = "RISKSHARE_TEST_IN_NETNS";

/// The crate root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The directory of the release binaries under test.
pub fn bin_dir() -> PathBuf {
    Path::new(env!("CARGO_BIN_EXE_riskshare"))
        .parent()
        .expect("binary directory")
        .to_path_buf()
}

/// Whether this process is the re-run inside the namespace.
pub fn inside() -> bool {
    std::env::var_os(INSIDE).is_some()
}

/// Whether we may create a network namespace; says loudly why not otherwise.
pub fn netns_available() -> bool {
    let ok = Command::new("unshare")
        .args(["-n", "true"])
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !ok {
        eprintln!(
            "\n*** SKIPPED: `unshare -n` is not permitted here; DDS tests need a private network \
             namespace (run as root) ***\n"
        );
    }
    ok
}

/// Runs test `test` of the current test binary again inside a fresh network namespace
/// and asserts that it ran there and passed. Returns `false` (after a loud message)
/// when namespaces are not permitted.
///
/// The re-run is also PID 1 of its own PID namespace: when it ends, the kernel kills
/// every process it started, so a wedged DDS process (see [`output_within`]) can neither
/// outlive the test nor hold its output pipes open.
pub fn rerun_in_netns(test: &str) -> bool {
    if !netns_available() {
        return false;
    }
    let exe = std::env::current_exe().expect("test executable");
    let out = Command::new("unshare")
        .args(["-n", "-p", "-f", "--mount-proc"])
        .args(["sh", "-c", "ip link set lo up && exec \"$@\"", "sh"])
        .arg(exe)
        .args(["--exact", test, "--nocapture", "--test-threads=1"])
        .env(INSIDE, "1")
        .current_dir(root())
        .output()
        .expect("run unshare");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "{test} failed inside the network namespace ({}):\n{stdout}\n{stderr}",
        out.status
    );
    assert!(
        stdout.contains("1 passed"),
        "{test} did not run inside the namespace:\n{stdout}\n{stderr}"
    );
    true
}

/// The body of a test that must run inside the namespace: there (the re-run) it runs
/// `body` on a multi-thread tokio runtime; outside, it re-executes the test there
/// ([`rerun_in_netns`]).
pub fn run_inside<F, Fut>(test: &str, body: F)
where
    F: FnOnce() -> Fut,
    Fut: std::future::Future<Output = ()>,
{
    if inside() {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .expect("runtime");
        rt.block_on(body());
        return;
    }
    rerun_in_netns(test);
}

/// Serialises the heavy tests of one test binary (DDS runs of up to 51 processes, a
/// Chromium each): on a 2-core machine, running them side by side (the harness's
/// default) starves them all (missed discovery, late commands, timings) and measures
/// nothing.
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// The Chromium the browser tests use: `RISKSHARE_CHROMIUM`, else Debian's
/// `/usr/bin/chromium` (what `launch_scripts/setup.sh --browser` installs).
pub fn chromium() -> PathBuf {
    std::env::var_os("RISKSHARE_CHROMIUM")
        .map_or_else(|| PathBuf::from("/usr/bin/chromium"), PathBuf::from)
}

/// Runs `cmd` with its output captured, for at most `limit`: `None` (after killing it)
/// if it has not exited by then. For runs that a library deadlock can wedge forever:
/// RustDDS 0.15.1's secure discovery can block its discovery thread on a full
/// notification channel while holding the discovery database's write lock, which the
/// event loop that drains the channel waits for (seen once in `tests/security.rs`).
/// Whatever the killed process started stays behind until the PID namespace of
/// [`rerun_in_netns`] ends.
pub fn output_within(cmd: &mut Command, limit: std::time::Duration) -> Option<Output> {
    use std::io::Read;
    let mut child = cmd
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn");
    let drain = |mut r: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut buf = Vec::new();
            let _ = r.read_to_end(&mut buf);
            buf
        })
    };
    let out = drain(Box::new(child.stdout.take().expect("stdout")));
    let err = drain(Box::new(child.stderr.take().expect("stderr")));
    let deadline = std::time::Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().expect("wait") {
            return Some(Output {
                status,
                stdout: out.join().expect("stdout reader"),
                stderr: err.join().expect("stderr reader"),
            });
        }
        if std::time::Instant::now() >= deadline {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
}

/// Runs `script` (bash) inside a fresh network namespace with only `lo` up, from the
/// crate root, with `RISKSHARE_BIN` naming the binaries.
pub fn in_netns(script: &str) -> Output {
    Command::new("unshare")
        .args(["-n", "bash", "-c"])
        .arg(format!("ip link set lo up || exit 97\n{script}"))
        .env("RISKSHARE_BIN", bin_dir())
        .current_dir(root())
        .output()
        .expect("run unshare")
}

/// The Python of the interop venv (`RISKSHARE_PYTHON`, set by tests/run.sh), or `None`
/// after a loud message.
pub fn python() -> Option<PathBuf> {
    match std::env::var_os("RISKSHARE_PYTHON") {
        Some(p) => Some(PathBuf::from(p)),
        None => {
            eprintln!(
                "\n*** SKIPPED the Python bag checks: RISKSHARE_PYTHON is not set (tests/run.sh \
                 sets it to the interop venv) ***\n"
            );
            None
        }
    }
}

/// Runs tests/interop/check_bag.py on `bag` and returns its JSON.
pub fn check_bag(py: &Path, bag: &Path) -> serde_json::Value {
    let out = Command::new(py)
        .arg(root().join("tests/interop/check_bag.py"))
        .arg(bag)
        .output()
        .expect("check_bag.py runs");
    assert!(
        out.status.success(),
        "check_bag.py {} failed:\n{}",
        bag.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("check_bag.py prints JSON")
}
