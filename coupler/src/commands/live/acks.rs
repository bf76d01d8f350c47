//! The coupler's receipts of its peers' `started` and last words.

use super::*;

/// The coupler's receipts of its peers' last words (see
/// [`schemas::lifecycle::await_ack`]).
#[derive(Default)]
pub(super) struct Acks {
    /// Peers that sent `finished` or `failed`.
    pub(super) finals: BTreeMap<String, Process>,
    /// What was last acknowledged to each.
    pub(super) acked: BTreeMap<String, Vec<TopicCount>>,
    /// Latest sim time seen, ns: acks are stamped with it (log_time never goes back).
    pub(super) t_ns: u64,
    /// Peers that said `started` and have not been told `attached` yet.
    pub(super) starting: BTreeMap<String, Process>,
    /// The coupler's scene, as a peer's `started` must name it.
    pub(super) scene: String,
}

impl Acks {
    /// For a run of the scene whose text is `scene_text`.
    pub(super) fn for_scene(scene_text: &str) -> Self {
        Acks {
            scene: schemas::lifecycle::scene_id(scene_text),
            ..Acks::default()
        }
    }

    /// Notes a peer's lifecycle message if it is a `started` or a last
    /// word; a `started` for another scene than the coupler's is an error.
    pub(super) fn note(&mut self, topic: &str, sent: &Sent) -> Result<()> {
        self.t_ns = self.t_ns.max(sent.header.log_time_ns);
        let Some(p) = Process::ALL
            .into_iter()
            .find(|p| schemas::topics::lifecycle_topic(*p).name == topic)
        else {
            return Ok(());
        };
        if let Ok(l) = decode::<Lifecycle>(topic, &sent.postcard) {
            match l.event {
                LifecycleEvent::Finished | LifecycleEvent::Failed => {
                    self.finals.insert(l.process, p);
                }
                LifecycleEvent::Started => {
                    if l.scene != self.scene {
                        bail!(
                            "{} was started with another scene than the coupler's (scene {} against {}): start micro-dpm, macro-pbe and the coupler with the same scene file",
                            l.process,
                            if l.scene.is_empty() {
                                "unnamed"
                            } else {
                                &l.scene
                            },
                            self.scene
                        );
                    }
                    self.starting.insert(l.process, p);
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// Answers each peer's `started` with `attached` once every subscriber
    /// has connected to the channels that now exist: a peer creates all its
    /// publishers before it says `started`, so after this nothing it sends
    /// can meet an unconnected subscriber (see `RawSubscriber::connect`).
    pub(super) fn attach(
        &mut self,
        subs: &[RawSubscriber],
        life: &mut LifecyclePublisher,
        rec: &mut Recorder,
    ) -> Result<()> {
        if self.starting.is_empty() {
            return Ok(());
        }
        for sub in subs {
            sub.connect()?;
        }
        for name in std::mem::take(&mut self.starting).into_keys() {
            // the peer may be gone already: a failed answer is no error
            if let Ok(sent) = life.send(
                LifecycleEvent::Attached,
                self.t_ns as f64 * 1e-9,
                &name,
                vec![],
            ) {
                rec.record(COUPLER_LIFECYCLE.channel(), &sent)?;
            }
        }
        Ok(())
    }

    /// Acknowledges, to each peer that has said its last word, what has been
    /// recorded of it, when that changed.
    pub(super) fn send(&mut self, life: &mut LifecyclePublisher, rec: &mut Recorder) -> Result<()> {
        for (name, &p) in &self.finals {
            let counts: Vec<TopicCount> = schemas::topics::published_by(p)
                .map(|c| TopicCount {
                    topic: c.topic.into(),
                    count: rec.counts.get(c.topic).copied().unwrap_or(0),
                })
                .collect();
            if self.acked.get(name) != Some(&counts) {
                // the peer may be gone already: a failed ack is no error
                if let Ok(sent) = life.send(
                    LifecycleEvent::Ack,
                    self.t_ns as f64 * 1e-9,
                    name,
                    counts.clone(),
                ) {
                    rec.record(COUPLER_LIFECYCLE.channel(), &sent)?;
                }
                self.acked.insert(name.clone(), counts);
            }
        }
        Ok(())
    }
}

/// Records everything waiting on `subs` and acknowledges last words;
/// returns how many messages there were.
pub(super) fn drain_into(
    subs: &[RawSubscriber],
    rec: &mut Recorder,
    acks: &mut Acks,
    life: &mut LifecyclePublisher,
) -> Result<usize> {
    let mut n = 0;
    for sub in subs {
        while let Some(sent) = sub.try_recv()? {
            rec.record(sub.channel(), &sent)?;
            acks.note(sub.channel().topic, &sent)?;
            n += 1;
        }
    }
    acks.attach(subs, life, rec)?;
    acks.send(life, rec)?;
    Ok(n)
}
