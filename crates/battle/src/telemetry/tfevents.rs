//! TensorBoard's event-file format, the part scalars need, written by hand (about a hundred
//! lines, against a protobuf code generator and its build step).
//!
//! A file is a sequence of TFRecords — `u64` length, masked CRC-32C of the length, the bytes,
//! masked CRC-32C of the bytes, all little-endian — each holding one `tensorflow.Event`
//! protobuf: `wall_time` (field 1, double), `step` (2, int64) and either `file_version`
//! (3, string; the first event, `brain.Event:2`) or `summary` (5), a `Summary` of repeated
//! `Value { tag = 1 (string), simple_value = 2 (float) }`.

use anyhow::{Context, Result, bail};
use serde_json::{Map, Value};
use std::path::Path;

const CASTAGNOLI: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI);

/// TFRecord's masked CRC-32C (`crc32c.mask` in TensorFlow).
pub fn masked_crc(bytes: &[u8]) -> u32 {
    let c = CASTAGNOLI.checksum(bytes);
    c.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// One event: the file-version header or one step's scalars.
#[derive(Clone, Debug, PartialEq)]
pub struct EventRecord {
    /// Seconds since the Unix epoch.
    pub wall_time: f64,
    /// The step the scalars belong to.
    pub step: i64,
    /// `Some` in the header event.
    pub file_version: Option<String>,
    /// (tag, value) of each scalar.
    pub values: Vec<(String, f32)>,
}

impl EventRecord {
    /// The header event every event file starts with.
    pub fn file_version(wall_time: f64) -> Self {
        EventRecord {
            wall_time,
            step: 0,
            file_version: Some("brain.Event:2".into()),
            values: Vec::new(),
        }
    }

    /// The event of a telemetry row: every numeric column but `step` and `unix_s` (null
    /// columns are left out), at the row's `unix_s`.
    pub fn from_row(row: &Map<String, Value>) -> Result<Self> {
        let step = row
            .get("step")
            .and_then(Value::as_i64)
            .context("a telemetry row without `step`")?;
        let wall_time = row.get("unix_s").and_then(Value::as_f64).unwrap_or(0.0);
        let values = row
            .iter()
            .filter(|(k, _)| *k != "step" && *k != "unix_s")
            .filter_map(|(k, v)| v.as_f64().map(|v| (k.clone(), v as f32)))
            .collect();
        Ok(EventRecord {
            wall_time,
            step,
            file_version: None,
            values,
        })
    }
}

fn varint(mut v: u64, out: &mut Vec<u8>) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn bytes_field(field: u64, bytes: &[u8], out: &mut Vec<u8>) {
    varint(field << 3 | 2, out);
    varint(bytes.len() as u64, out);
    out.extend_from_slice(bytes);
}

/// The TFRecord of `event`.
pub fn encode_event(event: &EventRecord) -> Vec<u8> {
    let mut e = Vec::new();
    e.push(1 << 3 | 1);
    e.extend_from_slice(&event.wall_time.to_le_bytes());
    e.push(2 << 3);
    varint(event.step as u64, &mut e);
    if let Some(v) = &event.file_version {
        bytes_field(3, v.as_bytes(), &mut e);
    } else {
        let mut summary = Vec::new();
        for (tag, v) in &event.values {
            let mut value = Vec::new();
            bytes_field(1, tag.as_bytes(), &mut value);
            value.push(2 << 3 | 5);
            value.extend_from_slice(&v.to_le_bytes());
            bytes_field(1, &value, &mut summary);
        }
        bytes_field(5, &summary, &mut e);
    }
    let len = (e.len() as u64).to_le_bytes();
    let mut record = Vec::with_capacity(e.len() + 16);
    record.extend_from_slice(&len);
    record.extend_from_slice(&masked_crc(&len).to_le_bytes());
    record.extend_from_slice(&e);
    record.extend_from_slice(&masked_crc(&e).to_le_bytes());
    record
}

/// A protobuf reader over one message's bytes.
struct Fields<'a>(&'a [u8]);

enum Field<'a> {
    Varint(u64),
    Fixed64([u8; 8]),
    Bytes(&'a [u8]),
    Fixed32([u8; 4]),
}

impl<'a> Fields<'a> {
    fn varint(&mut self) -> Result<u64> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let (&b, rest) = self.0.split_first().context("truncated varint")?;
            self.0 = rest;
            v |= u64::from(b & 0x7f) << shift;
            if b < 0x80 {
                return Ok(v);
            }
        }
        bail!("varint longer than 10 bytes")
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        if self.0.len() < n {
            bail!("truncated field");
        }
        let (head, rest) = self.0.split_at(n);
        self.0 = rest;
        Ok(head)
    }

    fn next(&mut self) -> Result<Option<(u64, Field<'a>)>> {
        if self.0.is_empty() {
            return Ok(None);
        }
        let key = self.varint()?;
        let field = match key & 7 {
            0 => Field::Varint(self.varint()?),
            1 => Field::Fixed64(self.take(8)?.try_into()?),
            2 => {
                let n = self.varint()? as usize;
                Field::Bytes(self.take(n)?)
            }
            5 => Field::Fixed32(self.take(4)?.try_into()?),
            w => bail!("unsupported wire type {w}"),
        };
        Ok(Some((key >> 3, field)))
    }
}

fn decode_event(bytes: &[u8]) -> Result<EventRecord> {
    let mut e = EventRecord {
        wall_time: 0.0,
        step: 0,
        file_version: None,
        values: Vec::new(),
    };
    let mut f = Fields(bytes);
    while let Some((n, field)) = f.next()? {
        match (n, field) {
            (1, Field::Fixed64(b)) => e.wall_time = f64::from_le_bytes(b),
            (2, Field::Varint(v)) => e.step = v as i64,
            (3, Field::Bytes(b)) => e.file_version = Some(String::from_utf8(b.to_vec())?),
            (5, Field::Bytes(summary)) => {
                let mut s = Fields(summary);
                while let Some((n, field)) = s.next()? {
                    let (1, Field::Bytes(value)) = (n, field) else {
                        continue;
                    };
                    let (mut tag, mut v) = (String::new(), f32::NAN);
                    let mut vf = Fields(value);
                    while let Some((n, field)) = vf.next()? {
                        match (n, field) {
                            (1, Field::Bytes(b)) => tag = String::from_utf8(b.to_vec())?,
                            (2, Field::Fixed32(b)) => v = f32::from_le_bytes(b),
                            _ => {}
                        }
                    }
                    e.values.push((tag, v));
                }
            }
            _ => {}
        }
    }
    Ok(e)
}

/// Every event of an event file, each record's two checksums verified.
pub fn read_events(path: &Path) -> Result<Vec<EventRecord>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading `{}`", path.display()))?;
    let mut rest = &bytes[..];
    let mut out = Vec::new();
    while !rest.is_empty() {
        let at = bytes.len() - rest.len();
        let bad = |what: &str| anyhow::anyhow!("`{}` at byte {at}: {what}", path.display());
        if rest.len() < 12 {
            return Err(bad("truncated record header"));
        }
        let (len, crc) = (&rest[..8], u32::from_le_bytes(rest[8..12].try_into()?));
        if masked_crc(len) != crc {
            return Err(bad("length checksum mismatch"));
        }
        let n = u64::from_le_bytes(len.try_into()?) as usize;
        if rest.len() < 12 + n + 4 {
            return Err(bad("truncated record"));
        }
        let data = &rest[12..12 + n];
        if masked_crc(data) != u32::from_le_bytes(rest[12 + n..16 + n].try_into()?) {
            return Err(bad("data checksum mismatch"));
        }
        out.push(decode_event(data).map_err(|e| bad(&e.to_string()))?);
        rest = &rest[16 + n..];
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_matches_its_check_value_and_tensorflows_mask() {
        // The CRC-32C check value of "123456789" (RFC 3720 / the CRC catalogue).
        assert_eq!(CASTAGNOLI.checksum(b"123456789"), 0xe306_9283);
        // TensorFlow's mask, ((c >> 15) | (c << 17)) + 0xa282ead8, worked out by hand.
        assert_eq!(masked_crc(b"123456789"), 0xc78a_b0e5);
    }

    #[test]
    fn the_header_event_has_tensorflows_exact_bytes() {
        // wall_time 0, step 0, file_version "brain.Event:2": the protobuf TensorFlow writes.
        let r = encode_event(&EventRecord::file_version(0.0));
        let data = &r[12..r.len() - 4];
        let mut expected = vec![0x09, 0, 0, 0, 0, 0, 0, 0, 0, 0x10, 0x00, 0x1a, 13];
        expected.extend_from_slice(b"brain.Event:2");
        assert_eq!(data, &expected[..]);
        assert_eq!(u64::from_le_bytes(r[..8].try_into().unwrap()), 26);
    }

    #[test]
    fn events_round_trip_and_damage_is_detected() {
        let e = EventRecord {
            wall_time: 1.7e9 + 0.25,
            step: 123_456_789_012,
            file_version: None,
            values: vec![("sac/critic_loss".into(), 0.125), ("labels".into(), 3.0)],
        };
        let mut bytes = encode_event(&EventRecord::file_version(5.0));
        bytes.extend(encode_event(&e));
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("events.out.tfevents.test");
        std::fs::write(&p, &bytes).unwrap();
        let back = read_events(&p).unwrap();
        assert_eq!(back[1], e);
        let n = bytes.len();
        bytes[n - 6] ^= 1;
        std::fs::write(&p, &bytes).unwrap();
        let err = read_events(&p).unwrap_err().to_string();
        assert!(err.contains("checksum"), "{err}");
        std::fs::write(&p, &bytes[..n - 3]).unwrap();
        assert!(
            read_events(&p)
                .unwrap_err()
                .to_string()
                .contains("truncated")
        );
    }
}
