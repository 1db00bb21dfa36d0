//! The physics child process: death, hangs, bad models and a missing interpreter are clear
//! errors within their timeouts, and nothing is left running.

mod physics_common;

use std::io::Write;
use std::time::{Duration, Instant};

use physics_common::{FRAME_US, hovering, room};
use sim::physics::{ChildOptions, PhysicsClient, PhysicsError, find_python};

fn alive(pid: u32) -> bool {
    // SAFETY: signal 0 only checks whether the process exists.
    unsafe { libc::kill(pid as i32, 0) == 0 }
}

#[test]
fn killing_the_child_mid_run_is_a_clear_error_within_a_second() {
    let s = room("", "");
    let mut q = hovering(&s, [0.0, 0.0, 1.5]);
    let h = q.hover_pwm();
    for _ in 0..100 {
        q.step([h; 4], FRAME_US).unwrap();
    }
    let pid = q.child_pid();
    // SAFETY: killing our own child by its pid.
    assert_eq!(unsafe { libc::kill(pid as i32, libc::SIGKILL) }, 0);
    let t = Instant::now();
    let err = loop {
        match q.step([h; 4], FRAME_US) {
            Ok(_) => assert!(t.elapsed() < Duration::from_secs(1), "still stepping"),
            Err(e) => break e,
        }
    };
    assert!(
        t.elapsed() < Duration::from_secs(1),
        "took {:?}",
        t.elapsed()
    );
    let msg = err.to_string();
    assert!(matches!(err, PhysicsError::Died(_)), "{err:?}");
    assert!(
        msg.contains("physics child") && msg.contains("signal 9"),
        "{msg}"
    );
    // The failure sticks: the next call says so at once instead of waiting.
    let again = q.step([h; 4], FRAME_US).unwrap_err();
    assert!(matches!(again, PhysicsError::Dead(_)), "{again:?}");
    assert!(!alive(pid));
}

#[test]
fn dropping_the_physics_ends_the_child() {
    let s = room("", "");
    let q = hovering(&s, [0.0, 0.0, 1.5]);
    let pid = q.child_pid();
    assert!(alive(pid));
    drop(q);
    assert!(!alive(pid), "child {pid} outlived its Quad");
}

#[test]
fn a_model_mujoco_rejects_is_reported_with_mujocos_message() {
    let xml = r#"<mujoco><worldbody><geom type="box" size="1 1"/></worldbody></mujoco>"#;
    let err = PhysicsClient::start(xml, &ChildOptions::default()).unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("MuJoCo rejected the model"), "{msg}");
    assert!(msg.contains("exited with status 3"), "{msg}");
}

#[test]
fn a_missing_interpreter_says_how_to_get_one() {
    let opts = ChildOptions {
        python: Some("/nonexistent/vobench/python".into()),
        ..ChildOptions::default()
    };
    let err = PhysicsClient::start("<mujoco/>", &opts).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("/nonexistent/vobench/python") && msg.contains("ci/setup.sh"),
        "{msg}"
    );
    assert!(find_python().is_ok(), "the venv this test suite runs with");
}

/// An executable shell script in a fresh temp folder, standing in for the interpreter.
/// Writes an executable script as a stand-in interpreter. A child `sh` writes it, so that the
/// write descriptor never exists in this multi-threaded process: a sibling test forking at the
/// wrong moment would inherit it and make our exec fail with ETXTBSY ("Text file busy").
fn fake_python(name: &str, body: &str) -> (std::path::PathBuf, std::path::PathBuf) {
    let dir = std::env::temp_dir().join(format!("vobench-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let script = dir.join("python");
    let mut sh = std::process::Command::new("sh")
        .arg("-c")
        .arg("cat > \"$0\" && chmod 755 \"$0\"")
        .arg(&script)
        .stdin(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = sh.stdin.take().unwrap();
    writeln!(stdin, "#!/bin/sh\n{body}").unwrap();
    drop(stdin);
    assert!(sh.wait().unwrap().success(), "could not write {script:?}");
    (dir, script)
}

#[test]
fn a_python_without_mujoco_says_to_run_the_setup_script() {
    // The venv's interpreter with its site-packages switched off (-S): no numpy, no MuJoCo.
    let venv = find_python().unwrap();
    let (dir, script) = fake_python("nomujoco", &format!("exec {} -S \"$@\"", venv.display()));
    let opts = ChildOptions {
        python: Some(script),
        ..ChildOptions::default()
    };
    let err = PhysicsClient::start("<mujoco/>", &opts).unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("No module named"), "{msg}");
    assert!(msg.contains("run ci/setup.sh"), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_hung_child_is_killed_and_reported_with_its_stderr() {
    // A stand-in "interpreter" that says something and then never answers.
    let (dir, script) = fake_python(
        "hang",
        "echo \"loading the model, slowly\" >&2\nexec sleep 30",
    );
    let opts = ChildOptions {
        python: Some(script),
        handshake_timeout: Duration::from_millis(500),
        ..ChildOptions::default()
    };
    let t = Instant::now();
    let err = PhysicsClient::start("<mujoco/>", &opts).unwrap_err();
    // Far below the child's 30 s sleep, with room for a loaded machine (it once took over
    // 2 s at load 5: spawning, killing and reaping all wait for a core).
    assert!(
        t.elapsed() < Duration::from_secs(5),
        "took {:?}",
        t.elapsed()
    );
    let msg = err.to_string();
    assert!(matches!(err, PhysicsError::Hung(_)), "{err:?}");
    assert!(
        msg.contains("did not answer the handshake within 500ms"),
        "{msg}"
    );
    assert!(msg.contains("loading the model, slowly"), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_handshake_reports_mujoco_4() {
    let s = room("", "");
    let q = hovering(&s, [0.0, 0.0, 1.5]);
    let hello = q.hello();
    assert!(hello.mujoco_version.starts_with("4."), "{hello:?}");
    let world = sim::world::World::from_scenario(&s);
    // The world's solids plus the drone's frame, collision hull and four rotors.
    assert_eq!(hello.ngeom as usize, world.solids.len() + 6);
}

/// A quad at 1.5 m in `scene` whose child spins `spin` before it sleeps, its motors settled
/// at hover; and the hover PWM.
fn settled_quad(scene: &scenes::Scenario, spin: Duration) -> (sim::physics::Quad, f64) {
    use sim::physics::{PhysicsOptions, Pose, Quad};
    let opts = PhysicsOptions {
        start: Some(Pose::level(nalgebra::Vector3::new(0.0, 0.0, 1.5), 0.0)),
        child: ChildOptions {
            spin,
            ..ChildOptions::default()
        },
        ..PhysicsOptions::default()
    };
    let mut q = Quad::for_scenario(scene, &opts).unwrap();
    let h = q.hover_pwm();
    q.motors_mut().settle([h; 4]);
    (q, h)
}

/// Both ways a reply can reach the bench (spinning on the shared page, or asleep on the pipe
/// and woken by a byte) give the same flight, and the sleeping way is really woken: its sleep
/// slices seldom run out (were the wake-up byte lost, every one would; on a loaded machine a
/// preempted child makes some run out, so the bar is half).
#[test]
fn the_sleeping_hand_over_is_woken_and_flies_the_same_as_the_spinning_one() {
    let s = room("", "");
    let fly = |spin: Duration| {
        let (mut q, h) = settled_quad(&s, spin);
        let mut path = Vec::new();
        for i in 0..400 {
            let pwm = h + if i % 100 < 50 { 40.0 } else { -40.0 };
            path.push(q.step([pwm; 4], FRAME_US).unwrap().position);
        }
        (path, q.handovers())
    };
    let (asleep, a) = fly(Duration::ZERO);
    assert_eq!(a.spun, 0, "{a:?}");
    assert_eq!(a.slept, 401, "{a:?}"); // the start's state request, then 400 steps
    assert!(
        a.slices_expired * 2 < a.slept,
        "wake-up bytes are not waking the bench: {a:?}"
    );
    let (spinning, b) = fly(Duration::from_millis(5));
    if cfg!(target_arch = "x86_64") {
        assert!(b.spun > 0, "{b:?}");
    }
    assert_eq!(asleep, spinning);
}

/// While the bench says it is busy (the loop's VO runs on both cores), the child sleeps
/// instead of spinning on the mailbox after its reply, so it leaves the core alone; the next
/// request still wakes it, and the flight is the same as without the hint.
///
/// Judged by the child's own "sleeping" word, not by how much CPU a spinner got: on a loaded
/// machine a `sched_yield` loop may get almost none (CI saw 1.4 ms of 200), which says nothing
/// about the hint.
#[test]
fn a_busy_bench_leaves_the_child_asleep_and_it_still_answers() {
    if !cfg!(target_arch = "x86_64") {
        return; // the child spins only where the bench does (x86's ordered stores)
    }
    // The child's time on a CPU, from its main thread's scheduler statistics (ns).
    let on_cpu = |pid: u32| -> f64 {
        let s = std::fs::read_to_string(format!("/proc/{pid}/schedstat")).unwrap();
        s.split_whitespace().next().unwrap().parse::<f64>().unwrap() * 1e-9
    };
    let s = room("", "");
    let fly = |hint: bool| {
        // A spin budget far longer than the bench is away: an untold child still spins.
        let (mut q, h) = settled_quad(&s, Duration::from_secs(20));
        let mut path = Vec::new();
        let mut away = Vec::new();
        for i in 0..40 {
            let pwm = h + if i % 20 < 10 { 40.0 } else { -40.0 };
            q.set_busy(false);
            path.push(q.step([pwm; 4], FRAME_US).unwrap().position);
            if i % 10 == 9 {
                // The bench is away for 200 ms, as the VO would be for a millisecond. A told
                // child must fall asleep (within 5 s, however loaded the machine).
                q.set_busy(hint);
                let before = on_cpu(q.child_pid());
                let start = Instant::now();
                std::thread::sleep(Duration::from_millis(200));
                while hint && !q.child_asleep() && start.elapsed() < Duration::from_secs(5) {
                    std::thread::sleep(Duration::from_millis(10));
                }
                let cpu = (on_cpu(q.child_pid()) - before) / start.elapsed().as_secs_f64();
                away.push((q.child_asleep(), cpu));
            }
        }
        (path, away)
    };
    let (told, told_away) = fly(true);
    let (untold, untold_away) = fly(false);
    assert_eq!(told, untold, "the hint changed the flight");
    for (&(asleep, cpu), &(untold_asleep, _)) in told_away.iter().zip(&untold_away) {
        assert!(asleep, "told the bench is busy, the child still spins");
        // Asleep, it only looks at its pipe once a millisecond.
        assert!(
            cpu < 0.05,
            "told the bench is busy, the child still ran {cpu} of the time"
        );
        assert!(
            !untold_asleep,
            "an untold child slept within its spin budget: the check cannot fail"
        );
    }
}
