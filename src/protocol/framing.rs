//! Framing: each message is a 4-byte little-endian length, then that many bytes of
//! msgpack (maps with named fields). A length above [`MAX_MESSAGE_BYTES`] is refused before
//! anything is allocated, so a child that writes garbage cannot make histnav allocate
//! gigabytes.

use serde::{de::DeserializeOwned, Serialize};
use std::io::{Read, Write};

/// The largest message either side accepts: a 4096×4096 RGB-D frame with semantics is
/// 200 MB; 256 MB leaves room for the rest.
pub const MAX_MESSAGE_BYTES: u32 = 256 << 20;

#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// The stream ended: cleanly between messages (`at_boundary`) or inside one.
    #[error("{}", if *.at_boundary { "the stream ended".to_string() } else { format!("the stream ended inside a message ({got} of {want} bytes)") })]
    Closed { at_boundary: bool, got: usize, want: usize },
    #[error("a message of {len} bytes is larger than the {max}-byte limit (not this protocol, or a broken writer)")]
    TooLarge { len: u32, max: u32 },
    #[error("a message is not valid msgpack for this protocol: {0}")]
    Decode(String),
    #[error("cannot encode a message: {0}")]
    Encode(String),
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// Reads bytes until `buf` is full; how many it got when the stream ended first.
fn fill(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

/// Reads one message (raw bytes) or says why not.
pub fn read_frame(r: &mut impl Read, max: u32) -> Result<Vec<u8>, FrameError> {
    let mut len = [0u8; 4];
    let got = fill(r, &mut len)?;
    if got < 4 {
        return Err(FrameError::Closed { at_boundary: got == 0, got, want: 4 });
    }
    let len = u32::from_le_bytes(len);
    if len > max {
        return Err(FrameError::TooLarge { len, max });
    }
    let mut buf = vec![0u8; len as usize];
    let got = fill(r, &mut buf)?;
    if got < buf.len() {
        return Err(FrameError::Closed { at_boundary: false, got: got + 4, want: len as usize + 4 });
    }
    Ok(buf)
}

/// Reads and decodes one message.
pub fn read_message<T: DeserializeOwned>(r: &mut impl Read) -> Result<T, FrameError> {
    let buf = read_frame(r, MAX_MESSAGE_BYTES)?;
    rmp_serde::from_slice(&buf).map_err(|e| FrameError::Decode(e.to_string()))
}

/// Encodes and writes one message, then flushes.
pub fn write_message<T: Serialize>(w: &mut impl Write, msg: &T) -> Result<(), FrameError> {
    let body = rmp_serde::to_vec_named(msg).map_err(|e| FrameError::Encode(e.to_string()))?;
    let len = u32::try_from(body.len())
        .ok()
        .filter(|&l| l <= MAX_MESSAGE_BYTES)
        .ok_or(FrameError::TooLarge { len: body.len().min(u32::MAX as usize) as u32, max: MAX_MESSAGE_BYTES })?;
    w.write_all(&len.to_le_bytes())?;
    w.write_all(&body)?;
    w.flush()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::messages::Request;

    #[test]
    fn messages_round_trip_and_bad_streams_say_what_is_wrong() {
        let mut buf = Vec::new();
        write_message(&mut buf, &Request::Reset { episode_id: "e-1".into() }).unwrap();
        write_message(&mut buf, &Request::Close).unwrap();
        let mut r = &buf[..];
        assert_eq!(read_message::<Request>(&mut r).unwrap(), Request::Reset { episode_id: "e-1".into() });
        assert_eq!(read_message::<Request>(&mut r).unwrap(), Request::Close);
        assert!(matches!(read_message::<Request>(&mut r), Err(FrameError::Closed { at_boundary: true, .. })));
        // Cut inside a message, a huge length, garbage.
        let cut = &buf[..buf.len() - 3];
        let mut r = cut;
        let _ = read_message::<Request>(&mut r).unwrap();
        assert!(matches!(read_message::<Request>(&mut r), Err(FrameError::Closed { at_boundary: false, .. })));
        let huge = [0xff, 0xff, 0xff, 0xff, 1, 2];
        assert!(matches!(read_message::<Request>(&mut &huge[..]), Err(FrameError::TooLarge { .. })));
        let junk = [3, 0, 0, 0, 0xc1, 0xc1, 0xc1];
        assert!(matches!(read_message::<Request>(&mut &junk[..]), Err(FrameError::Decode(_))));
    }
}
