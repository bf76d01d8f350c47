//! The peers as child processes: started, interrupted, reaped, and what
//! the coupler says when one dies or exits with messages missing.

use super::*;

/// A child process of the run.
pub(super) struct Peer {
    pub(super) process: Process,
    pub(super) child: Child,
}

pub(super) fn sibling_binary(name: &str) -> Result<PathBuf> {
    let me = std::env::current_exe().context("locating the coupler binary")?;
    let path = me.with_file_name(name);
    if path.exists() {
        Ok(path)
    } else {
        bail!(
            "{} not found next to the coupler; build all three with `cargo build --release` (or use --attach and start it by hand)",
            path.display()
        )
    }
}

/// Starts a peer. Its stderr stays the terminal's (a pipe through the
/// coupler would die with the coupler, and the survivors' last words with
/// it); what it says on its lifecycle channel goes into the recording's
/// foxglove.Log.
pub(super) fn spawn(
    process: Process,
    scene: &SceneSource,
    run_id: &str,
    scene_path: &Path,
    checkpoint_args: &[std::ffi::OsString],
) -> Result<Peer> {
    let bin = sibling_binary(process.name())?;
    let child = Command::new(&bin)
        .arg("run")
        .arg(scene_path)
        .arg("--run-id")
        .arg(run_id)
        .args(checkpoint_args)
        .env(schemas::lifecycle::CHILD_ENV, "1")
        .stdin(Stdio::null())
        .spawn()
        .with_context(|| {
            format!(
                "starting {} for scene {}",
                bin.display(),
                scene.display_name()
            )
        })?;
    Ok(Peer { process, child })
}

pub(super) fn interrupt(peers: &mut [Peer]) {
    for p in peers.iter() {
        // SAFETY: plain kill(2) on a child pid we own.
        unsafe {
            libc::kill(p.child.id() as libc::pid_t, libc::SIGINT);
        }
    }
}

/// How long an exited peer's missing messages must stay missing before
/// the run fails for them (they could still be in a buffer being drained).
pub(super) const SHORT_CONFIRM: Duration = Duration::from_millis(200);

/// The messages a finished peer that has exited said it published but
/// that never arrived, as a sentence, or `None`.
pub(super) fn missing_from_exited(
    state: &RunState,
    exited: &[Process],
    rec: &Recorder,
) -> Option<String> {
    for (process, last) in [
        (Process::Micro, &state.micro_finished),
        (Process::Macro, &state.macro_finished),
    ] {
        let Some(last) = last.as_ref().filter(|_| exited.contains(&process)) else {
            continue;
        };
        let short: Vec<String> = last
            .published
            .iter()
            .filter_map(|c| {
                // the last message counted those before it
                let want = c.count + u64::from(c.topic.ends_with("/lifecycle"));
                let got = rec.counts.get(c.topic.as_str()).copied().unwrap_or(0);
                (got < want).then(|| format!("{} of {want} on {}", want - got, c.topic))
            })
            .collect();
        if !short.is_empty() {
            return Some(format!(
                "{} exited, but {} never arrived (it was not acknowledged: was the coupler stopped or frozen?); the recording holds what did",
                process.name(),
                short.join(", ")
            ));
        }
    }
    None
}

/// What a run whose micro side died lacks: the statistics windows that
/// never arrived, by number and time ("" when none is missing).
pub(super) fn micro_lacking(state: &RunState, windows: u32) -> String {
    let Some(run) = &state.run else {
        return String::new();
    };
    let want = state.micro_windows(windows);
    let seen = state.windows_seen;
    if seen >= want {
        return String::new();
    }
    let at = |k: u32| run.statistics_from_s + f64::from(k) * run.window_s;
    format!(
        "; {seen} of {want} statistics windows arrived: windows {seen}–{} (t = {:.3}–{:.3} s) are not in the recording",
        want - 1,
        at(seen),
        at(want)
    )
}

/// The peers that should still be on the bus: those that have not said
/// they finished.
pub(super) fn expected_peers(state: &RunState) -> Vec<Process> {
    let mut p = Vec::new();
    if state.micro_finished.is_none() {
        p.push(Process::Micro);
    }
    if state.macro_finished.is_none() {
        p.push(Process::Macro);
    }
    p
}

/// Records who died and when; returns the reason.
pub(super) fn peer_lost(
    who: Process,
    how: &str,
    state: &RunState,
    life: &mut LifecyclePublisher,
    rec: &mut Recorder,
    kernel_pub: &Publisher<schemas::messages::KernelUpdate>,
    comparison_pub: &Publisher<schemas::messages::Comparison>,
) -> Result<String> {
    let why = format!(
        "{} died {how} at sim time {} s, wall clock {} ns",
        who.name(),
        state.sim_time_s,
        schemas::wall_clock_ns()
    );
    let sent = life.send(
        LifecycleEvent::PeerLost,
        state.sim_time_s,
        &why,
        published(kernel_pub, comparison_pub),
    )?;
    rec.record(COUPLER_LIFECYCLE.channel(), &sent)?;
    Ok(why)
}

pub(super) fn published<A: Message, B: Message>(
    a: &Publisher<A>,
    b: &Publisher<B>,
) -> Vec<TopicCount> {
    vec![
        TopicCount {
            topic: a.topic().into(),
            count: a.published(),
        },
        TopicCount {
            topic: b.topic().into(),
            count: b.published(),
        },
    ]
}

pub(super) fn reap(peers: &mut [Peer]) {
    let deadline = Instant::now() + SHUTDOWN_GRACE;
    for p in peers.iter_mut() {
        loop {
            match p.child.try_wait() {
                Ok(Some(_)) | Err(_) => break,
                Ok(None) if Instant::now() > deadline => {
                    let _ = p.child.kill();
                    let _ = p.child.wait();
                    break;
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(5)),
            }
        }
    }
}
