//! Tier 3 of reading: the assembly. The first chunk (it holds the header) is decoded
//! alone, the rest in parallel, and their items are taken in file order into one
//! [`Trace`]: messages decoded by topic, blobs kept by id, the first failure and any
//! damage noted. The result is the sequential one whatever the thread count.

use super::decode::{check_blob, decode_chunk, BlobView, Checked, Decoding, Item};
use super::layout::walk;
use super::{Blob, FileBytes, ReadError, ReadOptions, Trace, FRAME_TOPICS};
use crate::core::agent::StepRecord;
use crate::trace::chunks::{self, Unpacker};
use crate::trace::schema::*;
use crate::trace::*;
use std::collections::BTreeMap;
use std::sync::Arc;

/// Parses a trace's bytes (`p` names it in errors).
pub fn parse_trace_with<M: RunMeta>(p: &str, buf: Vec<u8>, options: ReadOptions) -> Result<Trace<M>, TraceError> {
    use rayon::prelude::*;
    let file = FileBytes(Arc::new(buf));
    let buf = file.0.as_slice();
    let layout = walk(buf).map_err(|e| TraceError::Unreadable { path: p.into(), message: e.to_string() })?;
    // Frame chunks may be left packed only when the whole data section is known intact.
    let may_skip = !options.verify_frames && layout.intact == Some(true);
    let unpacked: u64 = layout.chunks.iter().map(|c| c.unpacked).sum();
    let keeping = unpacked <= options.frame_budget as u64;
    let mut r = Read::<M> { options, keeping, topics: layout.summary_topics.clone(), ..Read::default() };
    // A chunk left packed is counted from its index.
    let skip = |r: &mut Read<M>, i: usize| {
        let loc = &layout.chunks[i];
        let frames_only =
            !loc.channels.is_empty() && loc.channels.iter().all(|id| r.topics.get(id).is_some_and(|t| FRAME_TOPICS.contains(&t.as_str())));
        if may_skip && frames_only {
            for (id, n) in &layout.indexed[i] {
                let topic = r.topics.get(id).cloned().unwrap_or_default();
                *r.channel_counts.entry(topic).or_insert(0) += n;
            }
        }
        may_skip && frames_only
    };
    // Chunk by chunk until the header is read (it opens the first chunk): a verified read
    // hashes RGB frames as request keys do, with the header's camera size.
    let (mut scratch, mut z) = (Vec::new(), Unpacker::default());
    let mut next = 0;
    while next < layout.chunks.len() && r.header.is_none() && (r.damage.is_none() || options.salvage) {
        if !skip(&mut r, next) {
            let items = decode_chunk::<M>(buf, &layout.chunks[next], &r.decoding(layout.intact), &mut scratch, &mut z);
            r.apply(items);
        }
        next += 1;
    }
    // Then the other chunks unpacked and their blobs checked in parallel, each into its
    // list of items, which are taken in file order: the result is the sequential one.
    let todo: Vec<usize> = (next..layout.chunks.len()).filter(|&i| !skip(&mut r, i)).collect();
    if r.damage.is_none() || options.salvage {
        let ctx = r.decoding(layout.intact);
        let parts: Vec<Vec<Item>> = todo
            .par_iter()
            .map_init(|| (Vec::new(), Unpacker::default()), |(scratch, z), &i| decode_chunk::<M>(buf, &layout.chunks[i], &ctx, scratch, z))
            .collect();
        for items in parts {
            r.apply(items);
            if r.damage.is_some() && !options.salvage {
                break;
            }
        }
    }
    if r.damage.is_none() {
        r.damage = layout.damage.map(ReadError::from).or(r.first_failure.take());
    }
    if r.damage.is_none() && layout.intact == Some(false) {
        // Every chunk passed its own CRC, so the damage lies between them (an index, an
        // attachment): nothing read is wrong, but the file is not as written.
        r.damage = Some(ReadError::DataSectionCrc);
    }
    let Some(header) = r.header else {
        return Err(match r.damage {
            Some(d) => TraceError::Unreadable { path: p.into(), message: format!("no readable header ({d})") },
            None => bad(p, "no header message: not a histnav trace"),
        });
    };
    if header.format_version > FORMAT_VERSION {
        return Err(TraceError::TooNew { path: p.into(), found: header.format_version, supported: FORMAT_VERSION });
    }
    Ok(Trace {
        path: p.into(),
        header,
        observations: r.observations,
        actions: r.actions,
        oracles: r.oracles,
        steps: r.steps,
        blobs: r.blobs,
        footer: r.footer,
        damage: r.damage,
        salvage: options.salvage.then(|| super::Salvage {
            damaged_chunks: r.damaged_chunks,
            chunks: layout.chunks.len(),
            unbroken: r.unbroken.into_iter().filter_map(|(t, (n, broken))| broken.then_some((t, n))).collect(),
        }),
        channel_counts: r.channel_counts,
        file_bytes: buf.len() as u64,
        options,
        intact: layout.intact == Some(true),
        chunks: layout.chunks,
        topics: r.topics,
        file: file.clone(),
    })
}

/// What reading collects, message by message.
struct Read<M: RunMeta> {
    options: ReadOptions,
    keeping: bool,
    topics: BTreeMap<u16, String>,
    header: Option<Header<M>>,
    observations: Vec<ObservationMsg>,
    actions: Vec<ActionMsg>,
    oracles: Vec<OracleMsg>,
    steps: Vec<StepRecord>,
    blobs: BTreeMap<String, Blob>,
    footer: Option<Footer<M>>,
    damage: Option<ReadError>,
    /// The first message that failed to decode or verify, in stream order.
    first_failure: Option<ReadError>,
    channel_counts: BTreeMap<String, u64>,
    /// A verified read: the image hash of every RGB frame, by blob id.
    image_sha256: BTreeMap<String, String>,
    /// Chunks that could not be unpacked (a salvage read goes on past them).
    damaged_chunks: usize,
    /// Per message topic: how many messages came in sequence from 1, and whether one is
    /// missing after them.
    unbroken: BTreeMap<String, (usize, bool)>,
}

impl<M: RunMeta> Default for Read<M> {
    fn default() -> Self {
        Read {
            options: ReadOptions::default(),
            keeping: false,
            topics: BTreeMap::new(),
            header: None,
            observations: Vec::new(),
            actions: Vec::new(),
            oracles: Vec::new(),
            steps: Vec::new(),
            blobs: BTreeMap::new(),
            footer: None,
            damage: None,
            first_failure: None,
            channel_counts: BTreeMap::new(),
            image_sha256: BTreeMap::new(),
            damaged_chunks: 0,
            unbroken: BTreeMap::new(),
        }
    }
}

impl<M: RunMeta> Read<M> {
    fn fail(&mut self, e: ReadError) {
        self.first_failure.get_or_insert(e);
    }

    /// What decoding a chunk needs to know of this read.
    fn decoding(&self, intact: Option<bool>) -> Decoding {
        Decoding {
            check_crc: intact != Some(true),
            verify_frames: self.options.verify_frames,
            keeping: self.keeping,
            camera: self.header.as_ref().map(|h| M::camera_size(&h.config)),
            topics: self.topics.clone(),
        }
    }

    /// Takes one chunk's items, in order; a damaged chunk ends the read.
    fn apply(&mut self, items: Vec<Item>) {
        for item in items {
            match item {
                Item::Channel(id, topic) => {
                    self.topics.insert(id, topic);
                }
                Item::Message { channel_id, sequence, data } => {
                    self.message(chunks::RawMessage { channel_id, sequence, log_time: 0, data: &data })
                }
                Item::Blob { channel_id, sequence, checked } => {
                    let topic = self.topics.get(&channel_id).cloned().unwrap_or_default();
                    *self.channel_counts.entry(topic.clone()).or_insert(0) += 1;
                    let what = |what: &'static str, e: &dyn std::fmt::Display| ReadError::Corrupt {
                        sequence,
                        topic: topic.clone(),
                        what,
                        message: e.to_string(),
                    };
                    self.take_blob(checked, &what);
                }
                Item::Fail(e) => self.fail(e),
                Item::Damage(e) => {
                    self.damaged_chunks += 1;
                    self.damage.get_or_insert(e.into());
                    return;
                }
            }
        }
    }

    fn take_blob(&mut self, checked: Result<Checked, ReadError>, what: &dyn Fn(&'static str, &dyn std::fmt::Display) -> ReadError) {
        match checked {
            Ok(c) => {
                if let Some(image) = c.image {
                    self.image_sha256.insert(c.id.clone(), image);
                }
                self.blobs.insert(c.id, c.blob);
            }
            Err(e) => self.fail(what("blob", &e)),
        }
    }

    fn message(&mut self, m: chunks::RawMessage<'_>) {
        let Some(topic) = self.topics.get(&m.channel_id).cloned() else {
            return self.fail(ReadError::UndefinedChannel { sequence: m.sequence, channel: m.channel_id });
        };
        *self.channel_counts.entry(topic.clone()).or_insert(0) += 1;
        let sequence = m.sequence;
        // Sequence numbers run 1, 2, … per topic in file order: the first one skipped marks
        // messages lost in a damaged chunk (only a salvage read reads past one).
        if self.options.salvage {
            let (n, broken) = self.unbroken.entry(topic.clone()).or_insert((0, false));
            if !*broken {
                if sequence as usize == *n + 1 {
                    *n += 1;
                } else {
                    *broken = true;
                }
            }
        }
        let what = |what: &'static str, e: &dyn std::fmt::Display| ReadError::Corrupt {
            sequence,
            topic: topic.clone(),
            what,
            message: e.to_string(),
        };
        match topic.as_str() {
            TOPIC_HEADER => match rmp_serde::from_slice::<Header<M>>(m.data) {
                // An id names files (pictures, exports): one that could leave a directory
                // makes the header corrupt, in every verb.
                Ok(h) => match M::episode_id_problem(&h.episode) {
                    Some(why) => self.fail(what("header", &format!("episode id {:?}: {why}", M::episode_id(&h.episode)))),
                    None => self.header = Some(h),
                },
                Err(e) => self.fail(what("header", &e)),
            },
            TOPIC_OBSERVATION => match rmp_serde::from_slice::<ObservationMsg>(m.data) {
                Ok(v) => {
                    // A verified read checks the recorded image hash against the pixels.
                    let cam = self.header.as_ref().map(|h| M::camera_size(&h.config));
                    if let (Some(rec), Some(found)) = (&v.image_sha256, self.image_sha256.get(&v.rgb)) {
                        if cam == Some((v.width, v.height)) && rec != found {
                            self.fail(what("observation", &format!("its image hash {rec} is not that of its RGB frame ({found})")));
                        }
                    }
                    self.observations.push(v)
                }
                Err(e) => self.fail(what("observation", &e)),
            },
            TOPIC_ACTION => match rmp_serde::from_slice(m.data) {
                Ok(v) => self.actions.push(v),
                Err(e) => self.fail(what("action", &e)),
            },
            TOPIC_ORACLE => match rmp_serde::from_slice(m.data) {
                Ok(v) => self.oracles.push(v),
                Err(e) => self.fail(what("oracle", &e)),
            },
            TOPIC_STEP => match rmp_serde::from_slice(m.data) {
                Ok(v) => self.steps.push(v),
                Err(e) => self.fail(what("step", &e)),
            },
            TOPIC_FOOTER => match rmp_serde::from_slice(m.data) {
                Ok(v) => self.footer = Some(v),
                Err(e) => self.fail(what("footer", &e)),
            },
            t if t == TOPIC_BLOB || FRAME_TOPICS.contains(&t) => match rmp_serde::from_slice::<BlobView>(m.data) {
                Ok(b) => {
                    let checked = check_blob(&b, &self.decoding(None));
                    self.take_blob(checked, &what);
                }
                Err(e) => self.fail(what("blob", &e)),
            },
            _ => {}
        }
    }
}

fn bad(path: &str, message: impl Into<String>) -> TraceError {
    TraceError::Invalid { path: path.into(), message: message.into() }
}
