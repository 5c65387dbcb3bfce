//! TensorBoard event files, written directly: TFRecord framing (length, masked CRC-32C of the
//! length, payload, masked CRC-32C of the payload) around `tensorflow.Event` protobuf messages
//! holding scalar summaries. TensorBoard reads `events.out.tfevents.*` files in a run folder.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use prost::Message;

/// `tensorflow.Event`, the fields a scalar log uses.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Event {
    /// Seconds since the Unix epoch.
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    /// Global step.
    #[prost(int64, tag = "2")]
    pub step: i64,
    /// Set on the first event of a file ("brain.Event:2").
    #[prost(string, optional, tag = "3")]
    pub file_version: Option<String>,
    /// The scalars.
    #[prost(message, optional, tag = "5")]
    pub summary: Option<Summary>,
}

/// `tensorflow.Summary`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Summary {
    /// The values.
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<SummaryValue>,
}

/// `tensorflow.Summary.Value` with a `simple_value`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct SummaryValue {
    /// Series name, e.g. `loss/q1`.
    #[prost(string, tag = "1")]
    pub tag: String,
    /// The value.
    #[prost(float, optional, tag = "2")]
    pub simple_value: Option<f32>,
}

const CRC32C: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI);

/// TFRecord's masked CRC-32C.
pub fn masked_crc32c(data: &[u8]) -> u32 {
    let c = CRC32C.checksum(data);
    (c.rotate_right(15)).wrapping_add(0xa282_ead8)
}

/// Frames `payload` as one TFRecord.
pub fn frame(payload: &[u8], out: &mut Vec<u8>) {
    let len = (payload.len() as u64).to_le_bytes();
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
    out.extend_from_slice(payload);
    out.extend_from_slice(&masked_crc32c(payload).to_le_bytes());
}

/// A TFRecord file that does not read back.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BadRecord {
    /// The file ends inside a record's header.
    #[error("truncated record header at byte {at}")]
    TruncatedHeader {
        /// Where the record starts.
        at: usize,
    },
    /// The file ends inside a record.
    #[error("truncated record at byte {at}")]
    Truncated {
        /// Where the record starts.
        at: usize,
    },
    /// A length or payload whose CRC does not match.
    #[error("bad {part} CRC at byte {at}")]
    Crc {
        /// `length` or `payload`.
        part: &'static str,
        /// Where the record starts.
        at: usize,
    },
}

/// Splits a TFRecord file into payloads, checking both CRCs of every record.
pub fn read_records(bytes: &[u8]) -> Result<Vec<Vec<u8>>, BadRecord> {
    let mut out = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        let head = bytes
            .get(at..at + 12)
            .ok_or(BadRecord::TruncatedHeader { at })?;
        let (len, crc) = head.split_at(8);
        let crc = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
        if masked_crc32c(len) != crc {
            return Err(BadRecord::Crc { part: "length", at });
        }
        let mut len8 = [0u8; 8];
        len8.copy_from_slice(len);
        let n = u64::from_le_bytes(len8) as usize;
        let body = bytes
            .get(at + 12..at + 12 + n + 4)
            .ok_or(BadRecord::Truncated { at })?;
        let (payload, crc) = body.split_at(n);
        if masked_crc32c(payload) != u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]) {
            return Err(BadRecord::Crc {
                part: "payload",
                at,
            });
        }
        out.push(payload.to_vec());
        at += 12 + n + 4;
    }
    Ok(out)
}

/// Appends scalar events to one event file.
#[derive(Debug)]
pub struct EventWriter {
    path: PathBuf,
    out: BufWriter<File>,
    buf: Vec<u8>,
}

use buoy_base::clock::unix_s as now_s;

impl EventWriter {
    /// Creates `dir/events.out.tfevents.<unix time>.<host>` and writes the version event.
    pub fn create(dir: &Path) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let host = std::fs::read_to_string("/etc/hostname")
            .ok()
            .map(|h| h.trim().to_string())
            .filter(|h| !h.is_empty() && h.chars().all(|c| c.is_ascii_alphanumeric() || c == '-'))
            .unwrap_or_else(|| "buoy".into());
        let secs = now_s() as u64;
        let mut path = dir.join(format!("events.out.tfevents.{secs}.{host}"));
        let mut k = 1;
        while path.exists() {
            path = dir.join(format!("events.out.tfevents.{secs}.{host}.{k}"));
            k += 1;
        }
        let mut w = Self {
            out: BufWriter::new(File::create(&path)?),
            path,
            buf: Vec::new(),
        };
        w.write_event(&Event {
            wall_time: now_s(),
            step: 0,
            file_version: Some("brain.Event:2".into()),
            summary: None,
        })?;
        w.flush()?;
        Ok(w)
    }

    /// The file written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn write_event(&mut self, e: &Event) -> std::io::Result<()> {
        self.buf.clear();
        frame(&e.encode_to_vec(), &mut self.buf);
        self.out.write_all(&self.buf)
    }

    /// Writes the scalars `(tag, value)` at `step`.
    pub fn scalars(&mut self, step: u64, values: &[(&str, f64)]) -> std::io::Result<()> {
        let e = Event {
            wall_time: now_s(),
            step: step as i64,
            file_version: None,
            summary: Some(Summary {
                value: values
                    .iter()
                    .map(|(tag, v)| SummaryValue {
                        tag: (*tag).to_string(),
                        simple_value: Some(*v as f32),
                    })
                    .collect(),
            }),
        };
        self.write_event(&e)
    }

    /// Flushes to the file.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_matches_the_standard_check_value() {
        // CRC-32C("123456789") = 0xE3069283 (RFC 3720, B.4).
        assert_eq!(CRC32C.checksum(b"123456789"), 0xE306_9283);
    }

    #[test]
    fn scalars_read_back_with_valid_framing() {
        let dir = std::env::temp_dir().join(format!("buoy-tfevents-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut w = EventWriter::create(&dir).expect("create");
        w.scalars(10, &[("loss/q1", 0.5), ("alpha", 0.25)])
            .expect("write");
        w.scalars(20, &[("loss/q1", 0.125)]).expect("write");
        w.flush().expect("flush");
        let bytes = std::fs::read(w.path()).expect("read");
        let records = read_records(&bytes).expect("records");
        assert_eq!(records.len(), 3);
        let first = Event::decode(records[0].as_slice()).expect("decode");
        assert_eq!(first.file_version.as_deref(), Some("brain.Event:2"));
        let e = Event::decode(records[1].as_slice()).expect("decode");
        assert_eq!(e.step, 10);
        let s = e.summary.expect("summary");
        assert_eq!(s.value[0].tag, "loss/q1");
        assert_eq!(s.value[0].simple_value, Some(0.5));
        assert_eq!(s.value[1].tag, "alpha");
        let mut broken = bytes.clone();
        let n = broken.len();
        broken[n - 6] ^= 1;
        assert!(read_records(&broken).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
