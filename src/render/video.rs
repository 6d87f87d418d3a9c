//! Frames -> MP4 video: H.264 (constrained baseline, yuv420p, which browsers and common players open)
//! by Cisco's OpenH264, built from its bundled source by the `openh264` crate, in an MP4 container
//! written by the `mp4` crate. No codec is written here: this file converts the encoder's Annex B
//! output (start codes) into the length-prefixed samples and the avcC parameter sets MP4 wants.

use anyhow::{Context, Result, bail};
use mp4::{AvcConfig, MediaConfig, Mp4Config, Mp4Sample, Mp4Writer, TrackConfig, TrackType};
use openh264::OpenH264API;
use openh264::encoder::{BitRate, Encoder, EncoderConfig, FrameRate, IntraFramePeriod, RateControlMode};
use openh264::formats::{RgbSliceU8, YUVBuffer};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// MP4 time units per second (the usual one for video).
const TIMESCALE: u32 = 90_000;

pub struct Video {
    path: PathBuf,
    encoder: Encoder,
    mp4: Mp4Writer<BufWriter<File>>,
    /// Source frame size, and the encoded one (rounded down to even sides, as 4:2:0 needs).
    src: (usize, usize),
    size: (usize, usize),
    frame_ticks: u32,
    frames: u64,
    track: bool,
}

/// NAL units of an Annex B stream (start codes removed).
fn nal_units(stream: &[u8]) -> impl Iterator<Item = &[u8]> {
    let mut starts = Vec::new();
    let mut i = 0;
    while i + 3 <= stream.len() {
        if stream[i..i + 3] == [0, 0, 1] {
            starts.push(i + 3);
            i += 3;
        } else {
            i += 1;
        }
    }
    let ends: Vec<usize> = starts.iter().skip(1).map(|&s| s - 3).chain(std::iter::once(stream.len())).collect();
    // a 4-byte start code leaves a zero before the next 3-byte one
    starts.into_iter().zip(ends).map(move |(s, e)| {
        let mut e = e;
        while e > s && stream[e - 1] == 0 {
            e -= 1;
        }
        &stream[s..e]
    })
}

impl Video {
    /// A video of `width` x `height` frames at `fps` frames per second, written to `path`.
    pub fn create(path: &Path, width: usize, height: usize, fps: f32) -> Result<Self> {
        let size = (width & !1, height & !1);
        if size.0 == 0 || size.1 == 0 || size.0 > u16::MAX as usize || size.1 > u16::MAX as usize {
            bail!("a video frame of {width} x {height} pixels cannot be encoded");
        }
        // High enough that the rendered scenes' flat colours and checker edges stay crisp.
        let bitrate = (size.0 * size.1) as f32 * fps * 0.4;
        let config = EncoderConfig::new()
            .bitrate(BitRate::from_bps(bitrate as u32))
            .max_frame_rate(FrameRate::from_hz(fps))
            .rate_control_mode(RateControlMode::Quality)
            .skip_frames(false)
            .intra_frame_period(IntraFramePeriod::from_num_frames((2.0 * fps).round().max(1.0) as u32));
        let encoder = Encoder::with_api_config(OpenH264API::from_source(), config)
            .map_err(|e| anyhow::anyhow!("cannot start the H.264 encoder: {e}"))?;
        let file = File::create(path).with_context(|| format!("cannot write {}", path.display()))?;
        let mp4 = Mp4Writer::write_start(
            BufWriter::new(file),
            &Mp4Config {
                major_brand: "isom".parse()?,
                minor_version: 512,
                compatible_brands: ["isom", "iso2", "avc1", "mp41"].iter().map(|b| b.parse()).collect::<std::result::Result<_, _>>()?,
                timescale: 1000,
            },
        )
        .with_context(|| format!("cannot write {}", path.display()))?;
        let frame_ticks = (TIMESCALE as f32 / fps).round() as u32;
        Ok(Self { path: path.to_path_buf(), encoder, mp4, src: (width, height), size, frame_ticks, frames: 0, track: false })
    }

    /// Appends one frame: interleaved 8-bit RGB of the size given to `create`.
    pub fn push(&mut self, rgb: &[u8]) -> Result<()> {
        let ((sw, sh), (w, h)) = (self.src, self.size);
        assert_eq!(rgb.len(), 3 * sw * sh, "a frame of {sw} x {sh} RGB pixels");
        let cropped: Vec<u8>;
        let pixels = if (sw, sh) == (w, h) {
            rgb
        } else {
            cropped = (0..h).flat_map(|y| &rgb[3 * y * sw..3 * (y * sw + w)]).copied().collect();
            &cropped
        };
        let yuv = YUVBuffer::from_rgb8_source(RgbSliceU8::new(pixels, (w, h)));
        let stream = self.encoder.encode(&yuv).map_err(|e| anyhow::anyhow!("H.264 encoding failed: {e}"))?.to_vec();
        let mut sample = Vec::with_capacity(stream.len() + 16);
        let (mut sps, mut pps) = (None, None);
        let mut sync = false;
        for nal in nal_units(&stream) {
            match nal.first().map(|b| b & 0x1f) {
                Some(7) => sps = Some(nal.to_vec()),
                Some(8) => pps = Some(nal.to_vec()),
                Some(t) => {
                    sync |= t == 5;
                    sample.extend((nal.len() as u32).to_be_bytes());
                    sample.extend(nal);
                }
                None => {}
            }
        }
        if !self.track {
            let (Some(seq_param_set), Some(pic_param_set)) = (sps, pps) else {
                bail!("the H.264 encoder's first frame has no parameter sets")
            };
            let avc = AvcConfig { width: w as u16, height: h as u16, seq_param_set, pic_param_set };
            self.mp4.add_track(&TrackConfig {
                track_type: TrackType::Video,
                timescale: TIMESCALE,
                language: "und".into(),
                media_conf: MediaConfig::AvcConfig(avc),
            })?;
            self.track = true;
        }
        let start_time = self.frames * self.frame_ticks as u64;
        let sample = Mp4Sample { start_time, duration: self.frame_ticks, rendering_offset: 0, is_sync: sync, bytes: sample.into() };
        self.mp4.write_sample(1, &sample).with_context(|| format!("cannot write {}", self.path.display()))?;
        self.frames += 1;
        Ok(())
    }

    /// Writes the MP4 index; returns the number of frames.
    pub fn finish(mut self) -> Result<u64> {
        self.mp4.write_end().with_context(|| format!("cannot write {}", self.path.display()))?;
        use std::io::Write;
        self.mp4.into_writer().flush().with_context(|| format!("cannot write {}", self.path.display()))?;
        Ok(self.frames)
    }
}

#[cfg(test)]
mod tests {
    use super::nal_units;

    #[test]
    fn annex_b_splits_into_nal_units_without_start_codes() {
        let s = [0, 0, 0, 1, 0x67, 1, 2, 0, 0, 1, 0x68, 3, 0, 0, 0, 1, 0x65, 4, 0, 5];
        let units: Vec<&[u8]> = nal_units(&s).collect();
        assert_eq!(units, vec![&[0x67, 1, 2][..], &[0x68, 3][..], &[0x65, 4, 0, 5][..]]);
    }
}
