//! Rendered views to files: planar float RGB (3, H, W) in [0, 1] -> 8-bit PNG.

use anyhow::{Context, Result};
use std::path::Path;

/// Writes one view (3, height, width) as an RGB PNG, each pixel blown up to `scale` x `scale`.
pub fn write_png(path: &Path, planar: &[f32], width: usize, height: usize, scale: usize) -> Result<()> {
    let plane = width * height;
    assert_eq!(planar.len(), 3 * plane, "a view is (3, height, width)");
    let (w, h) = (width * scale, height * scale);
    let mut rgb = Vec::with_capacity(3 * w * h);
    for y in 0..h {
        for x in 0..w {
            let j = (y / scale) * width + x / scale;
            rgb.extend((0..3).map(|c| (planar[c * plane + j].clamp(0.0, 1.0) * 255.0).round() as u8));
        }
    }
    let write = || -> Result<()> {
        let mut enc = png::Encoder::new(std::io::BufWriter::new(std::fs::File::create(path)?), w as u32, h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header()?;
        writer.write_image_data(&rgb)?;
        Ok(writer.finish()?)
    };
    write().with_context(|| format!("cannot write {}", path.display()))
}
