//! `#[repr(C)]` mirror of the WGSL struct of shaders/present.wgsl, the viewer's frame layout.

use bytemuck::{Pod, Zeroable};

/// Mirrors WGSL `PresentOpt`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct PresentOpt {
    pub width: u32,
    pub height: u32,
    pub n_view: u32,
    pub n_cam: u32,
    pub cols: u32,
    pub out_width: u32,
    pub out_height: u32,
    pub row: u32,
    pub x0: f32,
    pub y0: f32,
    pub scale: f32,
    pub bgra: u32,
    pub background: u32,
    pub pad0: u32,
    pub pad1: u32,
    pub pad2: u32,
}

impl PresentOpt {
    /// `n_view` views of `n_cam` cameras of `width` x `height` pixels, `cols` views to a row, fitted
    /// into an `out_width` x `out_height` window: as large as fits, centred on `background`.
    #[allow(clippy::too_many_arguments)]
    pub fn fit(
        n_view: u32,
        n_cam: u32,
        width: u32,
        height: u32,
        cols: u32,
        out_width: u32,
        out_height: u32,
        bgra: bool,
        background: [f32; 3],
    ) -> Self {
        let (mw, mh) = ((cols * n_cam * width) as f32, (n_view.div_ceil(cols) * height) as f32);
        let scale = (out_width as f32 / mw).min(out_height as f32 / mh);
        let [r, g, b] = background;
        Self {
            width,
            height,
            n_view,
            n_cam,
            cols,
            out_width,
            out_height,
            // A buffer-to-texture copy's rows are 256 bytes (64 pixels) apart.
            row: out_width.div_ceil(64) * 64,
            x0: 0.5 * (out_width as f32 - mw * scale),
            y0: 0.5 * (out_height as f32 - mh * scale),
            scale,
            bgra: bgra as u32,
            background: pack(if bgra { [b, g, r] } else { [r, g, b] }),
            pad0: 0,
            pad1: 0,
            pad2: 0,
        }
    }
}

/// WGSL pack4x8unorm of (r, g, b, 1): floor(0.5 + 255 clamp(x, 0, 1)) per byte, the first lowest.
pub fn pack(rgb: [f32; 3]) -> u32 {
    let b = |x: f32| (0.5 + 255.0 * x.clamp(0.0, 1.0)).floor() as u32;
    b(rgb[0]) | b(rgb[1]) << 8 | b(rgb[2]) << 16 | 255 << 24
}

#[cfg(test)]
mod tests {
    #[test]
    fn layout_matches_wgsl() {
        assert_wgsl_layout!(
            super::PresentOpt,
            "PresentOpt",
            [width, height, n_view, n_cam, cols, out_width, out_height, row, x0, y0, scale, bgra, background, pad0, pad1, pad2]
        );
    }

    #[test]
    fn fit_centres_the_mosaic() {
        // 4 views of 2 cameras of 64 x 64, 2 to a row: a 256 x 128 mosaic in a 640 x 480 window.
        let o = super::PresentOpt::fit(4, 2, 64, 64, 2, 640, 480, false, [0.0; 3]);
        assert_eq!((o.scale, o.x0, o.y0, o.row), (2.5, 0.0, 80.0, 640));
        let o = super::PresentOpt::fit(1, 1, 640, 480, 1, 641, 480, true, [1.0, 0.0, 0.0]);
        assert_eq!((o.scale, o.row, o.background), (1.0, 704, 0xff_ff_00_00));
    }
}
