//! The camera (METHOD §1 eq. 1–3, §5 eq. 7–8): P = projection·view, Q = P⁻¹, the screen
//! W×H and the node spacing h.
//!
//! froth follows the paper's convention: x and y get the perspective divide, z does not
//! (eq. 2), so zp = z' is linear in eye-space depth and back-projection (eq. 7–8) recovers w
//! from zp.

use crate::error::{Error, Result};
use crate::grid::{MAX_NODES, ScreenGrid};
use glam::{Mat4, Vec3, Vec4};

/// Most nodes per row or column: node indices are exact in f32 up to 2²⁴ (a grid of
/// [`MAX_NODES`] nodes could otherwise be 2²⁵ nodes wide).
const MAX_NODES_PER_AXIS: u64 = 1 << 24;

/// A validated camera: P and Q are finite and Q = P⁻¹.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    view: Mat4,
    projection: Mat4,
    p: Mat4,
    q: Mat4,
    grid: ScreenGrid,
}

impl Camera {
    /// A camera from view and projection matrices (column-vector convention, as glam), a screen
    /// of `width × height` pixels and node spacing `spacing` pixels.
    ///
    /// Errors: a zero or non-finite W, H or h, h larger than the screen, a grid over
    /// [`MAX_NODES`] or a row or column over 2²⁴ nodes, or a non-finite or non-invertible P.
    pub fn new(
        view: Mat4,
        projection: Mat4,
        width: u32,
        height: u32,
        spacing: f32,
    ) -> Result<Self> {
        let dim = |name, v: f32| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::InvalidParam { name, value: v as f64, expected: "finite and > 0" })
            }
        };
        dim("width", width as f32)?;
        dim("height", height as f32)?;
        dim("spacing", spacing)?;
        let (w, h) = (width as f32, height as f32);
        if spacing > w.min(h) {
            return Err(Error::InvalidParam {
                name: "spacing",
                value: spacing as f64,
                expected: "at most the smaller screen dimension",
            });
        }
        // Saturating: a tiny spacing must give GridTooLarge, not an overflow.
        let nx = (libm::floorf(w / spacing) as u64).saturating_add(1);
        let ny = (libm::floorf(h / spacing) as u64).saturating_add(1);
        if nx.saturating_mul(ny) > MAX_NODES {
            return Err(Error::GridTooLarge { nodes: nx.saturating_mul(ny) });
        }
        // The splat forms node coordinates i·h from `i as f32`, exact only below 2²⁴.
        for (name, v, n) in [("width", w, nx), ("height", h, ny)] {
            if n > MAX_NODES_PER_AXIS {
                return Err(Error::InvalidParam {
                    name,
                    value: v as f64,
                    expected: "at most (2^24 - 1)·spacing: 2^24 nodes per row and column",
                });
            }
        }
        let p = projection * view;
        // Invert in f64: f32's inverse loses digits of Q as fast as P's condition number grows,
        // and back-projection (eq. 7–8) reads every one of them.
        let p64 = p.as_dmat4();
        let det = p64.determinant();
        let q = p64.inverse().as_mat4();
        if !p.is_finite() || !det.is_finite() || det == 0.0 || !q.is_finite() {
            return Err(Error::SingularCamera { determinant: det as f32 });
        }
        let grid = ScreenGrid { width: w, height: h, spacing, nx: nx as usize, ny: ny as usize };
        Ok(Self { view, projection, p, q, grid })
    }

    /// Right-handed look-at with an OpenGL-style perspective (vertical field of view in
    /// radians), the camera of ../shared/data/dambreak/README.md.
    #[allow(clippy::too_many_arguments)]
    pub fn look_at_perspective(
        eye: Vec3,
        target: Vec3,
        up: Vec3,
        fov_y: f32,
        near: f32,
        far: f32,
        width: u32,
        height: u32,
        spacing: f32,
    ) -> Result<Self> {
        let aspect = width as f32 / height.max(1) as f32;
        let proj = Mat4::perspective_rh_gl(fov_y, aspect, near, far);
        Self::new(Mat4::look_at_rh(eye, target, up), proj, width, height, spacing)
    }

    /// The view matrix.
    pub fn view(&self) -> Mat4 {
        self.view
    }
    /// The projection matrix.
    pub fn projection(&self) -> Mat4 {
        self.projection
    }
    /// P = projection·view (METHOD eq. 1).
    pub fn p(&self) -> Mat4 {
        self.p
    }
    /// Q = P⁻¹ (METHOD eq. 7).
    pub fn q(&self) -> Mat4 {
        self.q
    }
    /// The node grid.
    pub fn grid(&self) -> ScreenGrid {
        self.grid
    }
    /// Entry p_kl of P (row k, column l, zero-based).
    pub fn p_entry(&self, k: usize, l: usize) -> f32 {
        self.p.col(l)[k]
    }
    /// Entry q_kl of Q (row k, column l, zero-based).
    pub fn q_entry(&self, k: usize, l: usize) -> f32 {
        self.q.col(l)[k]
    }

    /// Eq. 1–2: world point → (xp, yp, zp) in pixels and depth z'. `None` when w ≤ 0 (behind
    /// the camera) or the result is not finite.
    pub fn project_point(&self, x: Vec3) -> Option<Vec3> {
        let c = self.p * Vec4::new(x.x, x.y, x.z, 1.0);
        if !(c.w > 0.0) {
            return None;
        }
        let s = Vec3::new(
            self.grid.width * (0.5 + c.x / (2.0 * c.w)),
            self.grid.height * (0.5 + c.y / (2.0 * c.w)),
            c.z,
        );
        s.is_finite().then_some(s)
    }

    /// Eq. 7–8: (xp, yp, zp) → world point. `None` when the denominator of eq. 8 vanishes or the
    /// result is not finite.
    pub fn unproject_point(&self, s: Vec3) -> Option<Vec3> {
        let nx = -1.0 + 2.0 * s.x / self.grid.width;
        let ny = -1.0 + 2.0 * s.y / self.grid.height;
        let q = |k, l| self.q_entry(k, l);
        let den = q(3, 0) * nx + q(3, 1) * ny + q(3, 3);
        let w = (1.0 - q(3, 2) * s.z) / den;
        let x = self.q * Vec4::new(nx * w, ny * w, s.z, w);
        let x = x.truncate();
        (den != 0.0 && x.is_finite()).then_some(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam() -> Camera {
        Camera::look_at_perspective(
            Vec3::new(0.0, 1.5, 5.0),
            Vec3::new(0.0, 0.9, 0.0),
            Vec3::Y,
            45f32.to_radians(),
            0.1,
            20.0,
            1920,
            1080,
            2.0,
        )
        .unwrap()
    }

    #[test]
    fn grid_counts_nodes_on_both_screen_edges() {
        let g = cam().grid();
        assert_eq!((g.nx, g.ny), (961, 541));
        assert_eq!((g.tiles_x(), g.tiles_y()), (31, 17));
    }

    #[test]
    fn bad_cameras_are_typed_errors() {
        let v = Mat4::IDENTITY;
        assert!(matches!(Camera::new(v, Mat4::ZERO, 8, 8, 1.0), Err(Error::SingularCamera { .. })));
        let nan = Mat4::from_diagonal(Vec4::new(f32::NAN, 1.0, 1.0, 1.0));
        assert!(matches!(Camera::new(v, nan, 8, 8, 1.0), Err(Error::SingularCamera { .. })));
        assert!(matches!(
            Camera::new(v, v, 0, 8, 1.0),
            Err(Error::InvalidParam { name: "width", .. })
        ));
        assert!(matches!(
            Camera::new(v, v, 8, 8, 0.0),
            Err(Error::InvalidParam { name: "spacing", .. })
        ));
        assert!(matches!(
            Camera::new(v, v, 8, 8, f32::NAN),
            Err(Error::InvalidParam { name: "spacing", .. })
        ));
        assert!(matches!(
            Camera::new(v, v, 1 << 16, 1 << 16, 1.0),
            Err(Error::GridTooLarge { .. })
        ));
    }

    #[test]
    fn behind_the_camera_does_not_project() {
        assert!(cam().project_point(Vec3::new(0.0, 1.5, 6.0)).is_none());
        let s = cam().project_point(Vec3::new(0.0, 0.9, 0.0)).unwrap();
        assert!((s.x - 960.0).abs() < 1e-3 && (s.y - 540.0).abs() < 1e-3);
    }
}
