//! A Vec-backed [`Workspace`]: the std adapter's owned buffers.

use froth_core::{Camera, Capacities, Layout, Result, Workspace};

/// Owns the memory block of a [`Workspace`] and re-carves the view on demand (the frame state
/// lives in the block's header, so this costs nothing and keeps every map between frames).
#[derive(Debug)]
pub struct OwnedWorkspace {
    layout: Layout,
    block: Vec<u64>,
}

impl OwnedWorkspace {
    /// Allocates and initialises a block for `layout`.
    pub fn new(layout: Layout) -> Result<Self> {
        let mut block = vec![0u64; layout.bytes().div_ceil(8)];
        Workspace::from_pod(layout, &mut block)?;
        Ok(Self { layout, block })
    }

    /// A block for the camera's grid and the given capacities.
    pub fn for_camera(camera: &Camera, capacities: Capacities) -> Result<Self> {
        Self::new(Layout::new(camera.grid(), capacities))
    }

    /// The layout.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.block.len() * 8
    }

    /// The workspace view over the block. The block is private and no public froth API writes
    /// arbitrary values into live foam, so the view skips the scan of the live foam
    /// ([`Workspace::resume_trusted`]; ≈ 3 ms per 10⁶ foam particles on one thread, every
    /// frame).
    pub fn workspace(&mut self) -> Workspace<'_> {
        Workspace::resume_trusted(self.layout, bytemuck::cast_slice_mut(&mut self.block))
            .expect("the block was initialised for this layout by OwnedWorkspace::new")
    }
}
