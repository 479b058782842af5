//! Pictures of the screen maps as PNG (readable colour maps, row 0 of the grid at the bottom
//! of the image, as yp grows upward in METHOD eq. 2).

use froth_core::Maps;
use froth_core::source::Candidates;
use std::fmt;
use std::io;
use std::path::Path;

/// An 8-bit RGB image.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Image {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Row-major RGB bytes, top row first.
    pub rgb: Vec<u8>,
}

impl Image {
    /// A black image.
    pub fn new(width: usize, height: usize) -> Self {
        Self { width, height, rgb: vec![0; width * height * 3] }
    }

    /// Sets pixel (x, y) with y counted from the top.
    pub fn put(&mut self, x: usize, y: usize, c: [u8; 3]) {
        let at = (y * self.width + x) * 3;
        self.rgb[at..at + 3].copy_from_slice(&c);
    }

    /// Writes the image as PNG, to a temporary name first so a failed write leaves no half
    /// file.
    pub fn write_png(&self, path: &Path) -> io::Result<()> {
        let tmp = path.with_extension("png.tmp");
        {
            let file = io::BufWriter::new(std::fs::File::create(&tmp)?);
            let mut enc = png::Encoder::new(file, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            enc.set_compression(png::Compression::Fast);
            let mut w = enc.write_header().map_err(io::Error::other)?;
            w.write_image_data(&self.rgb).map_err(io::Error::other)?;
            w.finish().map_err(io::Error::other)?;
        }
        std::fs::rename(&tmp, path)
    }

    /// The mean absolute difference of the RGB bytes of `self` and `other`, in [0, 255].
    /// Errors when the sizes differ.
    pub fn mean_abs_diff(&self, other: &Image) -> Result<f64, SizeMismatch> {
        let sum: u64 = self.diffs(other)?.map(|d| d.unsigned_abs() as u64).sum();
        Ok(sum as f64 / self.rgb.len().max(1) as f64)
    }

    /// Byte-wise differences; errors when the sizes differ.
    fn diffs<'a>(
        &'a self,
        other: &'a Image,
    ) -> Result<impl Iterator<Item = i32> + 'a, SizeMismatch> {
        if (self.width, self.height) != (other.width, other.height) {
            return Err(SizeMismatch {
                left: (self.width, self.height),
                right: (other.width, other.height),
            });
        }
        Ok(self.rgb.iter().zip(&other.rgb).map(|(&a, &b)| a as i32 - b as i32))
    }
}

/// Two images compared by [`psnr`] or [`Image::mean_abs_diff`] differ in size.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SizeMismatch {
    /// Width and height of the first image.
    pub left: (usize, usize),
    /// Width and height of the second image.
    pub right: (usize, usize),
}

impl fmt::Display for SizeMismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "images differ in size: {}×{} and {}×{}",
            self.left.0, self.left.1, self.right.0, self.right.1
        )
    }
}

impl std::error::Error for SizeMismatch {}

/// Peak signal-to-noise ratio of `b` against `a` in dB over the RGB bytes,
/// 10·log₁₀(255² / MSE): +∞ for identical images, lower for larger differences (the "no visual
/// loss" measure of METHOD §10 step 6, on foam-only pictures). Errors when the sizes differ.
pub fn psnr(a: &Image, b: &Image) -> Result<f64, SizeMismatch> {
    let sum: u64 = a.diffs(b)?.map(|d| (d * d) as u64).sum();
    if sum == 0 {
        return Ok(f64::INFINITY);
    }
    let mse = sum as f64 / a.rgb.len() as f64;
    Ok(10.0 * (255.0 * 255.0 / mse).log10())
}

/// A colour map: evenly spaced RGB stops, linearly interpolated.
#[derive(Clone, Copy, Debug)]
pub struct ColorMap(&'static [[u8; 3]]);

/// Perceptually uniform viridis (dark blue → yellow), for depth.
pub const VIRIDIS: ColorMap = ColorMap(&[
    [68, 1, 84],
    [71, 44, 122],
    [59, 81, 139],
    [44, 113, 142],
    [33, 144, 141],
    [39, 173, 129],
    [92, 200, 99],
    [170, 220, 50],
    [253, 231, 37],
]);

/// Perceptually uniform inferno (black → purple → yellow), for acceleration.
pub const INFERNO: ColorMap = ColorMap(&[
    [0, 0, 4],
    [31, 12, 72],
    [85, 15, 109],
    [136, 34, 106],
    [186, 54, 85],
    [227, 89, 51],
    [249, 140, 10],
    [249, 201, 50],
    [252, 255, 164],
]);

impl ColorMap {
    /// The colour at `t` ∈ [0, 1] (clamped; NaN maps to 0).
    pub fn at(&self, t: f32) -> [u8; 3] {
        let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
        let x = t * (self.0.len() - 1) as f32;
        let i = (x as usize).min(self.0.len() - 2);
        let f = x - i as f32;
        let (a, b) = (self.0[i], self.0[i + 1]);
        std::array::from_fn(|k| (a[k] as f32 + (b[k] as f32 - a[k] as f32) * f).round() as u8)
    }
}

/// Diverging blue–white–red, for signed curvature (concave blue, convex red).
pub const DIVERGING: ColorMap = ColorMap(&[
    [33, 102, 172],
    [103, 169, 207],
    [209, 229, 240],
    [247, 247, 247],
    [253, 219, 199],
    [239, 138, 98],
    [178, 24, 43],
]);

/// Colour of nodes no water covers.
pub const EMPTY: [u8; 3] = [12, 12, 16];

fn node_image(maps: &Maps, mut colour: impl FnMut(usize) -> [u8; 3]) -> Image {
    let g = maps.grid;
    let mut img = Image::new(g.nx, g.ny);
    for j in 0..g.ny {
        for i in 0..g.nx {
            let n = j * g.nx + i;
            let c = if maps.depth[n].is_finite() { colour(n) } else { EMPTY };
            img.put(i, g.ny - 1 - j, c);
        }
    }
    img
}

/// The depth map Z: near water bright, far water dark (viridis over the covered range).
pub fn depth_image(maps: &Maps) -> Image {
    let (lo, hi) = maps
        .depth
        .iter()
        .filter(|z| z.is_finite())
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &z| (a.min(z), b.max(z)));
    let range = (hi - lo).max(f32::MIN_POSITIVE);
    node_image(maps, |n| VIRIDIS.at(1.0 - (maps.depth[n] - lo) / range))
}

/// The acceleration map D on a log scale from `threshold` (δ, METHOD eq. 6) to the frame's
/// maximum (inferno); covered nodes at or below δ are drawn dark blue, so the candidate
/// region of eq. 6 is exactly the warm part.
pub fn accel_image(maps: &Maps, threshold: f32) -> Image {
    let hi = maps.accel.iter().copied().filter(|d| d.is_finite()).fold(threshold, f32::max);
    let (l0, l1) = (threshold.max(f32::MIN_POSITIVE).ln(), hi.max(f32::MIN_POSITIVE).ln());
    node_image(maps, |n| {
        let d = maps.accel[n];
        if d > threshold {
            INFERNO.at(0.15 + 0.85 * (d.ln() - l0) / (l1 - l0).max(1e-6))
        } else {
            [20, 40, 90]
        }
    })
}

/// The foam sources of METHOD §2–3: candidate nodes (eq. 6) coloured by mean curvature H on
/// a diverging scale clamped at ±`kappa_ref` (or orange when no curvature is given), other
/// covered nodes in grey.
pub fn sources_image(
    maps: &Maps,
    candidates: &Candidates,
    curvature: Option<&[f32]>,
    kappa_ref: f32,
) -> Image {
    node_image(maps, |n| match (candidates.mask[n] != 0, curvature) {
        (false, _) => [70, 70, 78],
        (true, Some(h)) => DIVERGING.at(0.5 + 0.5 * h[n] / kappa_ref),
        (true, None) => [249, 140, 10],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_maps_hit_their_end_stops_and_clamp() {
        assert_eq!(VIRIDIS.at(0.0), [68, 1, 84]);
        assert_eq!(VIRIDIS.at(1.0), [253, 231, 37]);
        assert_eq!(INFERNO.at(2.0), INFERNO.at(1.0));
        assert_eq!(INFERNO.at(f32::NAN), INFERNO.at(0.0));
        assert_eq!(VIRIDIS.at(0.0625), [70, 23, 103]);
    }

    #[test]
    fn png_round_trips_through_the_decoder() {
        let mut img = Image::new(3, 2);
        img.put(2, 1, [1, 2, 3]);
        let dir = std::env::temp_dir().join(format!("froth-png-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.png");
        img.write_png(&path).unwrap();
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&path).unwrap()));
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (3, 2));
        assert_eq!(&buf[..info.buffer_size()], &img.rgb[..]);
        assert!(!path.with_extension("png.tmp").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
