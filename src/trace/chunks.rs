//! The MCAP container, walked record by record without copying.
//!
//! Owns the file-level reading that [`super::reader`] builds on: top-level records borrow
//! the file's bytes; a chunk is unpacked in one call into a buffer of its stated size and
//! its CRC is checked there; the records inside a chunk borrow that buffer. Records are
//! parsed by the `mcap` crate ([`mcap::parse_record`]); this module only frames them
//! (opcode, little-endian length, body — the MCAP spec's record layout) and decides what
//! to unpack.
//!
//! Promises: no panic on any input (a record that runs past the end of the file is an
//! error naming its offset); a chunk whose bytes do not match its CRC is never handed on;
//! [`data_section_intact`] tells, for the cost of one CRC over the compressed file, whether
//! every byte of the data section is as written.

use mcap::records::{op, ChunkHeader};

/// What can be wrong with the container, by record (offsets are bytes into the file, or
/// into the unpacked chunk for the records inside one).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChunkError {
    #[error("the file does not start with MCAP's magic bytes")]
    NoMagic,
    #[error("the file does not end with MCAP's magic after its footer at byte {at}")]
    NoClosingMagic { at: usize },
    #[error("the file ends at byte {at} without MCAP's footer (truncated)")]
    NoFooter { at: usize },
    #[error("truncated record header at byte {at}")]
    TruncatedHeader { at: usize },
    #[error("the record at byte {at} needs {needs} bytes, {left} are left (truncated)")]
    TruncatedRecord { at: usize, needs: u64, left: usize },
    /// A record the `mcap` crate parsed as something else, or could not parse.
    #[error("the {what} at byte {at} {}", match .message { Some(m) => format!("is corrupt: {m}"), None => "could not be read in place".to_string() })]
    BadRecord { what: &'static str, at: usize, message: Option<String> },
    #[error("the chunk at byte {at} claims {size} bytes unpacked (corrupt header)")]
    OversizedChunk { at: usize, size: u64 },
    #[error("the chunk at byte {at} does not decompress: {message}")]
    Decompress { at: usize, message: String },
    #[error("the chunk at byte {at} uses compression `{compression}`, which histnav does not write or read")]
    UnknownCompression { at: usize, compression: String },
    #[error("the chunk at byte {at} unpacks to {found} bytes, its header says {size} (corrupt)")]
    WrongSize { at: usize, found: usize, size: u64 },
    #[error("the chunk at byte {at} fails its CRC (stored {saved:#010x}, computed {calculated:#010x}): the file is corrupt")]
    BadChunkCrc { at: usize, saved: u32, calculated: u32 },
    #[error("the summary section fails its CRC (stored {saved:#010x}, computed {calculated:#010x}): the file is corrupt")]
    BadSummaryCrc { saved: u32, calculated: u32 },
    #[error("cannot start zstd: {0}")]
    Zstd(String),
}

/// A record at `offset` in its buffer: opcode and body (the bytes after the length).
#[derive(Debug, Clone, Copy)]
pub struct RawRecord<'a> {
    pub offset: usize,
    pub op: u8,
    pub body: &'a [u8],
}

/// Walks records laid out back to back (a file after its magic, or an unpacked chunk).
pub struct Records<'a> {
    buf: &'a [u8],
    pos: usize,
    /// Within a file: stop at its footer record (the closing magic follows it).
    file: bool,
    after_footer: bool,
    done: bool,
}

impl<'a> Records<'a> {
    /// The records of a whole MCAP file; an error if it does not start with MCAP's magic.
    pub fn file(buf: &'a [u8]) -> Result<Self, ChunkError> {
        if !buf.starts_with(mcap::MAGIC) {
            return Err(ChunkError::NoMagic);
        }
        Ok(Records { buf, pos: mcap::MAGIC.len(), file: true, after_footer: false, done: false })
    }

    /// The records inside an unpacked chunk.
    pub fn inner(buf: &'a [u8]) -> Self {
        Records { buf, pos: 0, file: false, after_footer: false, done: false }
    }
}

impl<'a> Iterator for Records<'a> {
    type Item = Result<RawRecord<'a>, ChunkError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        if self.after_footer {
            self.done = true;
            let ok = &self.buf[self.pos..] == mcap::MAGIC;
            return (!ok).then_some(Err(ChunkError::NoClosingMagic { at: self.pos }));
        }
        let rest = self.buf.len() - self.pos;
        if rest == 0 {
            self.done = true;
            // A chunk simply ends; a file must end with its footer record and magic.
            return self.file.then_some(Err(ChunkError::NoFooter { at: self.pos }));
        }
        if rest < 9 {
            self.done = true;
            return Some(Err(ChunkError::TruncatedHeader { at: self.pos }));
        }
        let op = self.buf[self.pos];
        let mut len = [0u8; 8];
        len.copy_from_slice(&self.buf[self.pos + 1..self.pos + 9]);
        let len = u64::from_le_bytes(len);
        if len > (rest - 9) as u64 {
            self.done = true;
            return Some(Err(ChunkError::TruncatedRecord { at: self.pos, needs: len, left: rest - 9 }));
        }
        let start = self.pos + 9;
        let body = &self.buf[start..start + len as usize];
        let rec = RawRecord { offset: self.pos, op, body };
        self.pos = start + len as usize;
        self.after_footer = self.file && op == op::FOOTER;
        Some(Ok(rec))
    }
}

/// A chunk record of the file: where it is, its header, its compressed bytes.
#[derive(Debug, Clone)]
pub struct Chunk<'a> {
    pub offset: usize,
    pub header: ChunkHeader,
    pub compressed: &'a [u8],
}

impl<'a> Chunk<'a> {
    pub fn parse(rec: RawRecord<'a>) -> Result<Self, ChunkError> {
        match mcap::parse_record(op::CHUNK, rec.body) {
            Ok(mcap::records::Record::Chunk { header, data: std::borrow::Cow::Borrowed(compressed) }) => {
                Ok(Chunk { offset: rec.offset, header, compressed })
            }
            Ok(_) => Err(ChunkError::BadRecord { what: "chunk", at: rec.offset, message: None }),
            Err(e) => Err(ChunkError::BadRecord { what: "chunk", at: rec.offset, message: Some(e.to_string()) }),
        }
    }

    /// Unpacks the chunk into `out` (its previous contents are dropped) and checks its CRC
    /// with `check_crc` (a reader that has matched the data section's CRC over the
    /// compressed bytes knows them intact already).
    pub fn unpack(&self, out: &mut Vec<u8>, zstd: &mut Unpacker, check_crc: bool) -> Result<(), ChunkError> {
        let size = self.header.uncompressed_size;
        // A size no chunk of ours reaches: a damaged header, not an allocation to attempt.
        if size > MAX_CHUNK_BYTES {
            return Err(ChunkError::OversizedChunk { at: self.offset, size });
        }
        out.clear();
        let decompress = |e: std::io::Error| ChunkError::Decompress { at: self.offset, message: e.to_string() };
        match self.header.compression.as_str() {
            "" => out.extend_from_slice(self.compressed),
            // The stated size is believed up to what the compressed bytes can plausibly
            // hold: then one allocation of that size and one decompression into it.
            "zstd" if size <= plausible_unpacked(self.compressed.len()) => {
                out.reserve(size as usize);
                zstd.ctx()?.decompress_to_buffer(self.compressed, out).map_err(decompress)?;
            }
            // Beyond (a damaged size field, or data that compresses extraordinarily well):
            // streamed, so memory grows only with what the bytes really unpack to, up to
            // the stated size and one byte more (to tell a wrong size).
            "zstd" => {
                use std::io::Read;
                let d = zstd::stream::read::Decoder::with_buffer(self.compressed).map_err(decompress)?;
                d.take(size + 1).read_to_end(out).map_err(decompress)?;
            }
            other => return Err(ChunkError::UnknownCompression { at: self.offset, compression: other.to_string() }),
        }
        if out.len() as u64 != size {
            return Err(ChunkError::WrongSize { at: self.offset, found: out.len(), size });
        }
        let crc = self.header.uncompressed_crc;
        if check_crc && crc != 0 {
            let found = crc32fast::hash(out);
            if found != crc {
                return Err(ChunkError::BadChunkCrc { at: self.offset, saved: crc, calculated: found });
            }
        }
        Ok(())
    }
}

/// Chunks larger than this when unpacked are refused as corrupt (ours are a few MB), so a
/// damaged header cannot ask for an allocation of gigabytes.
const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// The most a chunk's stated unpacked size is believed before anything is unpacked: 16 MiB
/// (ours at 640×480 are 1–3 MB), or 64 times its compressed size (our frames compress 3–30×).
fn plausible_unpacked(compressed: usize) -> u64 {
    (16u64 << 20).max(64 * compressed as u64)
}

/// A reusable zstd decompression context, made on first use.
#[derive(Default)]
pub struct Unpacker(Option<zstd::bulk::Decompressor<'static>>);

impl Unpacker {
    fn ctx(&mut self) -> Result<&mut zstd::bulk::Decompressor<'static>, ChunkError> {
        if self.0.is_none() {
            self.0 = Some(zstd::bulk::Decompressor::new().map_err(|e| ChunkError::Zstd(e.to_string()))?);
        }
        Ok(self.0.as_mut().expect("just made"))
    }
}

/// A message record in place: its channel, sequence, log time and payload.
pub struct RawMessage<'a> {
    pub channel_id: u16,
    pub sequence: u32,
    pub log_time: u64,
    pub data: &'a [u8],
}

/// Reads a message record in place (the body borrows the buffer it lies in).
pub fn message(rec: RawRecord<'_>) -> Result<RawMessage<'_>, ChunkError> {
    match mcap::parse_record(op::MESSAGE, rec.body) {
        Ok(mcap::records::Record::Message { header, data: std::borrow::Cow::Borrowed(data) }) => {
            Ok(RawMessage { channel_id: header.channel_id, sequence: header.sequence, log_time: header.log_time, data })
        }
        Ok(_) => Err(ChunkError::BadRecord { what: "message", at: rec.offset, message: None }),
        Err(e) => Err(ChunkError::BadRecord { what: "message", at: rec.offset, message: Some(e.to_string()) }),
    }
}

/// A channel record: its id and topic.
pub fn channel(rec: RawRecord<'_>) -> Result<(u16, String), ChunkError> {
    match mcap::parse_record(op::CHANNEL, rec.body) {
        Ok(mcap::records::Record::Channel(c)) => Ok((c.id, c.topic)),
        Ok(_) => Err(ChunkError::BadRecord { what: "channel", at: rec.offset, message: None }),
        Err(e) => Err(ChunkError::BadRecord { what: "channel", at: rec.offset, message: Some(e.to_string()) }),
    }
}

/// A message-index record's channel and how many messages of it the chunk before holds
/// (its entries are 16 bytes each: log time and offset).
pub fn message_index(rec: RawRecord<'_>) -> Option<(u16, u64)> {
    let b = rec.body;
    let channel = u16::from_le_bytes(b.get(..2)?.try_into().ok()?);
    let len = u32::from_le_bytes(b.get(2..6)?.try_into().ok()?);
    Some((channel, len as u64 / 16))
}

/// Whether the data section (magic up to the data-end record at `data_end`) matches the
/// CRC the writer stored in that record: one CRC over the compressed bytes, so every chunk
/// is known intact before any is unpacked. None when the file stores no CRC (0).
pub fn data_section_intact(buf: &[u8], data_end: RawRecord<'_>) -> Option<bool> {
    let stored = u32::from_le_bytes(data_end.body.get(..4)?.try_into().ok()?);
    (stored != 0).then(|| crc32fast::hash(&buf[..data_end.offset]) == stored)
}

/// Whether the summary section (from its start through the footer's `summary_offset_start`
/// field, as the MCAP spec defines the footer's CRC) matches the CRC the footer stores.
/// None when the file stores no summary or no CRC.
pub fn summary_intact(buf: &[u8], footer: RawRecord<'_>) -> Option<Result<(), ChunkError>> {
    let b = footer.body;
    let start = u64::from_le_bytes(b.get(..8)?.try_into().ok()?) as usize;
    let saved = u32::from_le_bytes(b.get(16..20)?.try_into().ok()?);
    let end = footer.offset + 1 + 8 + 16;
    if start == 0 || saved == 0 || start > end || end > buf.len() {
        return None;
    }
    let calculated = crc32fast::hash(&buf[start..end]);
    Some(if calculated == saved { Ok(()) } else { Err(ChunkError::BadSummaryCrc { saved, calculated }) })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny_mcap() -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        {
            let mut w = mcap::WriteOptions::new().compression(Some(mcap::Compression::Zstd)).create(&mut out).unwrap();
            let sid = w.add_schema("s", "jsonschema", b"{}").unwrap();
            let cid = w.add_channel(sid, "/t", "msgpack", &Default::default()).unwrap();
            for i in 0..10u32 {
                let h = mcap::records::MessageHeader { channel_id: cid, sequence: i, log_time: i as u64, publish_time: i as u64 };
                w.write_to_known_channel(&h, &vec![i as u8; 1000]).unwrap();
            }
            w.finish().unwrap();
        }
        out.into_inner()
    }

    fn messages(buf: &[u8]) -> Result<Vec<(u32, Vec<u8>)>, ChunkError> {
        let mut out = Vec::new();
        let (mut scratch, mut z) = (Vec::new(), Unpacker::default());
        for r in Records::file(buf)? {
            let r = r?;
            if r.op == op::CHUNK {
                Chunk::parse(r)?.unpack(&mut scratch, &mut z, true)?;
                for m in Records::inner(&scratch) {
                    let m = m?;
                    if m.op == op::MESSAGE {
                        let m = message(m)?;
                        out.push((m.sequence, m.data.to_vec()));
                    }
                }
            }
        }
        Ok(out)
    }

    #[test]
    fn reads_what_the_mcap_writer_wrote() {
        let buf = tiny_mcap();
        let m = messages(&buf).unwrap();
        assert_eq!(m.len(), 10);
        assert!(m.iter().enumerate().all(|(i, (s, d))| *s == i as u32 && d == &vec![i as u8; 1000]));
        let end = Records::file(&buf).unwrap().map(|r| r.unwrap()).find(|r| r.op == op::DATA_END).unwrap();
        assert_eq!(data_section_intact(&buf, end), Some(true));
    }

    #[test]
    fn damage_is_an_error_never_a_panic() {
        let buf = tiny_mcap();
        for cut in 0..buf.len() {
            let _ = messages(&buf[..cut]);
            if cut > 8 {
                assert!(messages(&buf[..cut]).is_err(), "a cut at {cut} passes");
            }
        }
        let end = Records::file(&buf).unwrap().map(|r| r.unwrap()).find(|r| r.op == op::DATA_END).unwrap();
        for at in 8..end.offset {
            let mut b = buf.clone();
            b[at] ^= 0x20;
            let _ = messages(&b);
            let rec = Records::file(&b).ok().and_then(|r| r.filter_map(Result::ok).find(|r| r.op == op::DATA_END));
            if let Some(rec) = rec {
                assert_ne!(data_section_intact(&b, rec), Some(true), "a flip at {at} goes unseen");
            }
        }
        assert!(Records::file(b"not mcap").is_err());
    }

    #[test]
    fn a_chunk_that_compresses_beyond_belief_is_streamed_and_a_wrong_size_refused() {
        // 20 MiB of one byte: a few hundred bytes compressed, past what is believed up front.
        let data = vec![7u8; 20 << 20];
        let compressed = zstd::bulk::compress(&data, 3).unwrap();
        assert!(20 << 20 > plausible_unpacked(compressed.len()));
        let chunk = |size: u64| Chunk {
            offset: 0,
            header: mcap::records::ChunkHeader {
                message_start_time: 0,
                message_end_time: 0,
                uncompressed_size: size,
                uncompressed_crc: crc32fast::hash(&data),
                compression: "zstd".into(),
                compressed_size: compressed.len() as u64,
            },
            compressed: &compressed,
        };
        let (mut out, mut z) = (Vec::new(), Unpacker::default());
        chunk(20 << 20).unpack(&mut out, &mut z, true).unwrap();
        assert!(out == data);
        // A stated size that is not the real one fails either way, allocating only what
        // the bytes unpack to (and a byte).
        for size in [(20 << 20) - 1, (20 << 20) + 1, 1 << 29] {
            assert!(matches!(chunk(size).unpack(&mut out, &mut z, true), Err(ChunkError::WrongSize { .. })), "{size}");
            assert!(out.capacity() < 64 << 20, "{size}: {} bytes reserved", out.capacity());
        }
    }
}
