//! Rendered views to pixels and files: planar float RGB (3, H, W) in [0, 1] -> 8-bit RGB, PNG.

use anyhow::{Context, Result};
use std::path::Path;

/// The (width, height) of `n` views of width x height on a grid of `cols` columns, each enlarged
/// `scale` times.
pub fn tile_size(n: usize, cols: usize, width: usize, height: usize, scale: usize) -> (usize, usize) {
    (cols * width * scale, n.div_ceil(cols) * height * scale)
}

/// Interleaved 8-bit RGB of views laid out on a grid of `cols` columns, each view (3, height,
/// width) blown up to `scale` x `scale` pixels; unused cells stay black. `view(i)` gives view i's
/// planes. Returns the pixels and the image's width and height.
pub fn tile_rgb8<'a>(
    n: usize,
    cols: usize,
    width: usize,
    height: usize,
    scale: usize,
    view: impl Fn(usize) -> &'a [f32],
) -> (Vec<u8>, usize, usize) {
    let plane = width * height;
    let (tw, th) = (width * scale, height * scale);
    let (w, h) = tile_size(n, cols, width, height, scale);
    let mut rgb = vec![0u8; 3 * w * h];
    let mut line = vec![0u8; 3 * tw];
    for i in 0..n {
        let planar = view(i);
        assert_eq!(planar.len(), 3 * plane, "a view is (3, height, width)");
        let (x0, y0) = ((i % cols) * tw, (i / cols) * th);
        for y in 0..height {
            // one enlarged row, then copied to its `scale` output rows
            for x in 0..width {
                let px: [u8; 3] = std::array::from_fn(|c| (planar[c * plane + y * width + x].clamp(0.0, 1.0) * 255.0).round() as u8);
                for k in 0..scale {
                    line[3 * (x * scale + k)..][..3].copy_from_slice(&px);
                }
            }
            for k in 0..scale {
                let at = 3 * ((y0 + y * scale + k) * w + x0);
                rgb[at..at + 3 * tw].copy_from_slice(&line);
            }
        }
    }
    (rgb, w, h)
}

/// Writes interleaved 8-bit RGB pixels as a PNG.
pub fn write_rgb8_png(path: &Path, rgb: &[u8], width: usize, height: usize) -> Result<()> {
    let write = || -> Result<()> {
        let mut enc = png::Encoder::new(std::io::BufWriter::new(std::fs::File::create(path)?), width as u32, height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header()?;
        writer.write_image_data(rgb)?;
        Ok(writer.finish()?)
    };
    write().with_context(|| format!("cannot write {}", path.display()))
}

/// Writes one view (3, height, width) as an RGB PNG, each pixel blown up to `scale` x `scale`.
pub fn write_png(path: &Path, planar: &[f32], width: usize, height: usize, scale: usize) -> Result<()> {
    let (rgb, w, h) = tile_rgb8(1, 1, width, height, scale, |_| planar);
    write_rgb8_png(path, &rgb, w, h)
}
