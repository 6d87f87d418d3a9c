//! TensorBoard event files, written directly in their documented format: TFRecord framing (length,
//! masked CRC-32C of the length, payload, masked CRC-32C of the payload) around protobuf `Event`
//! messages. Only scalars (`Summary.Value.simple_value`) are needed, so the encoder is a few lines and
//! the project carries no protobuf dependency.

use super::crc32c::crc32c;
use anyhow::{Context, Result};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

pub struct EventWriter {
    path: PathBuf,
    /// None: a writer that keeps nothing (a distributed run's ranks but 0).
    out: Option<BufWriter<File>>,
}

impl EventWriter {
    /// A new event file in `dir` (TensorBoard's naming: events.out.tfevents.<seconds>.<host>).
    pub fn create(dir: &Path) -> Result<Self> {
        let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH)?.as_secs();
        let host = std::fs::read_to_string("/etc/hostname").map(|h| h.trim().to_string()).unwrap_or_else(|_| "localhost".into());
        let path = dir.join(format!("events.out.tfevents.{secs}.{host}"));
        let out = BufWriter::new(File::create(&path).with_context(|| format!("cannot create {}", path.display()))?);
        let mut w = Self { path, out: Some(out) };
        let mut ev = Vec::new();
        double_field(&mut ev, 1, wall_time());
        bytes_field(&mut ev, 3, b"brain.Event:2");
        w.record(&ev)?;
        Ok(w)
    }

    /// A writer that writes nothing.
    pub fn none() -> Self {
        Self { path: PathBuf::new(), out: None }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// One scalar at `step`.
    /// Perf/resident_mib, the process's resident memory (where the OS tells it): memory that grows
    /// over a run shows here.
    pub fn resident_memory(&mut self, step: i64) -> Result<()> {
        crate::host::resident_mib().map_or(Ok(()), |mib| self.scalar("Perf/resident_mib", step, mib as f32))
    }

    pub fn scalar(&mut self, tag: &str, step: i64, value: f32) -> Result<()> {
        let mut val = Vec::new();
        bytes_field(&mut val, 1, tag.as_bytes());
        key(&mut val, 2, 5);
        val.extend(value.to_le_bytes());
        let mut summary = Vec::new();
        bytes_field(&mut summary, 1, &val);
        let mut ev = Vec::new();
        double_field(&mut ev, 1, wall_time());
        key(&mut ev, 2, 0);
        varint(&mut ev, step as u64);
        bytes_field(&mut ev, 5, &summary);
        self.record(&ev)
    }

    /// Makes everything written so far durable (TensorBoard may read the file while training runs).
    pub fn flush(&mut self) -> Result<()> {
        if let Some(out) = &mut self.out {
            out.flush()?;
        }
        Ok(())
    }

    fn record(&mut self, data: &[u8]) -> Result<()> {
        let Some(out) = &mut self.out else { return Ok(()) };
        let len = (data.len() as u64).to_le_bytes();
        out.write_all(&len)?;
        out.write_all(&masked_crc(&len).to_le_bytes())?;
        out.write_all(data)?;
        out.write_all(&masked_crc(data).to_le_bytes())?;
        Ok(())
    }
}

fn wall_time() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

fn key(out: &mut Vec<u8>, field: u32, wire: u32) {
    varint(out, ((field << 3) | wire) as u64);
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn double_field(out: &mut Vec<u8>, field: u32, v: f64) {
    key(out, field, 1);
    out.extend(v.to_le_bytes());
}

fn bytes_field(out: &mut Vec<u8>, field: u32, b: &[u8]) {
    key(out, field, 2);
    varint(out, b.len() as u64);
    out.extend(b);
}

/// Every scalar of an event file written by `EventWriter` (or TensorBoard): (tag, step, value) in
/// file order. Checks the framing and the checksums.
pub fn read_scalars(path: &Path) -> Result<Vec<(String, i64, f32)>> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let bad = || anyhow::anyhow!("{}: not a valid event file", path.display());
    let mut out = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        let head = bytes.get(at..at + 12).ok_or_else(bad)?;
        let len = u64::from_le_bytes(head[..8].try_into().unwrap()) as usize;
        let data = bytes.get(at + 12..(at + 12).saturating_add(len)).ok_or_else(bad)?;
        let crc = bytes.get(at + 12 + len..at + 16 + len).ok_or_else(bad)?;
        if u32::from_le_bytes(head[8..].try_into().unwrap()) != masked_crc(&head[..8])
            || u32::from_le_bytes(crc.try_into().unwrap()) != masked_crc(data)
        {
            return Err(bad());
        }
        let mut step = 0;
        let mut values = Vec::new();
        for (field, v) in fields(data).ok_or_else(bad)? {
            match (field, v) {
                (2, Field::Varint(s)) => step = s as i64,
                (5, Field::Bytes(summary)) => {
                    for (_, val) in fields(summary).ok_or_else(bad)? {
                        let Field::Bytes(val) = val else { continue };
                        let (mut tag, mut x) = (String::new(), None);
                        for (f, v) in fields(val).ok_or_else(bad)? {
                            match (f, v) {
                                (1, Field::Bytes(t)) => tag = String::from_utf8_lossy(t).into_owned(),
                                (2, Field::Fixed32(b)) => x = Some(f32::from_le_bytes(b)),
                                _ => {}
                            }
                        }
                        values.extend(x.map(|x| (tag, x)));
                    }
                }
                _ => {}
            }
        }
        out.extend(values.into_iter().map(|(tag, x)| (tag, step, x)));
        at += 16 + len;
    }
    Ok(out)
}

enum Field<'a> {
    Varint(u64),
    Bytes(&'a [u8]),
    Fixed32([u8; 4]),
    Fixed64,
}

/// The (field number, value) pairs of one protobuf message; None if it is malformed.
fn fields(mut b: &[u8]) -> Option<Vec<(u32, Field<'_>)>> {
    fn varint(b: &mut &[u8]) -> Option<u64> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let (&byte, rest) = b.split_first()?;
            *b = rest;
            v |= ((byte & 0x7f) as u64) << shift;
            if byte < 0x80 {
                return Some(v);
            }
        }
        None
    }
    fn take<'a>(b: &mut &'a [u8], n: usize) -> Option<&'a [u8]> {
        let (head, rest) = (b.get(..n)?, b.get(n..)?);
        *b = rest;
        Some(head)
    }
    let mut out = Vec::new();
    while !b.is_empty() {
        let k = varint(&mut b)?;
        let v = match k & 7 {
            0 => Field::Varint(varint(&mut b)?),
            1 => take(&mut b, 8).map(|_| Field::Fixed64)?,
            2 => {
                let n = varint(&mut b)? as usize;
                Field::Bytes(take(&mut b, n)?)
            }
            5 => Field::Fixed32(take(&mut b, 4)?.try_into().ok()?),
            _ => return None,
        };
        out.push(((k >> 3) as u32, v));
    }
    Some(out)
}

fn masked_crc(data: &[u8]) -> u32 {
    let c = crc32c(data);
    c.rotate_right(15).wrapping_add(0xa282_ead8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_are_framed_and_checksummed() {
        let dir = std::env::temp_dir().join(format!("grasp-gpu-tb-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut w = EventWriter::create(&dir).unwrap();
        w.scalar("Train/mean_reward", 7, 0.5).unwrap();
        w.flush().unwrap();
        let bytes = std::fs::read(w.path()).unwrap();
        let mut at = 0;
        let mut payloads = Vec::new();
        while at < bytes.len() {
            let len = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) as usize;
            assert_eq!(u32::from_le_bytes(bytes[at + 8..at + 12].try_into().unwrap()), masked_crc(&bytes[at..at + 8]));
            let data = &bytes[at + 12..at + 12 + len];
            assert_eq!(u32::from_le_bytes(bytes[at + 12 + len..at + 16 + len].try_into().unwrap()), masked_crc(data));
            payloads.push(data.to_vec());
            at += 16 + len;
        }
        assert_eq!(payloads.len(), 2);
        assert!(payloads[0].windows(13).any(|w| w == b"brain.Event:2"));
        let p = &payloads[1];
        assert!(p.windows(17).any(|w| w == b"Train/mean_reward"));
        assert!(p.windows(4).any(|w| w == 0.5f32.to_le_bytes()));
    }

    #[test]
    fn the_reader_gives_back_what_the_writer_wrote_and_rejects_a_corrupt_file() {
        let dir = std::env::temp_dir().join(format!("grasp-gpu-tb-read-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut w = EventWriter::create(&dir).unwrap();
        w.scalar("Loss/action", 10, 0.25).unwrap();
        w.scalar("Buffer/size", 300, 2400.0).unwrap();
        w.flush().unwrap();
        let got = read_scalars(w.path()).unwrap();
        assert_eq!(got, vec![("Loss/action".to_string(), 10, 0.25), ("Buffer/size".to_string(), 300, 2400.0)]);
        let mut bytes = std::fs::read(w.path()).unwrap();
        let last = bytes.len() - 6;
        bytes[last] ^= 1;
        std::fs::write(w.path(), &bytes).unwrap();
        assert!(read_scalars(w.path()).is_err(), "a flipped bit fails the checksum");
    }
}
