//! The k-d tree both outlier filters search, built with kiddo over the finite input points.

use kiddo::immutable::float::kdtree::ImmutableKdTree;
use maploc_geom::cloud::is_finite;
use maploc_geom::PointCloud;

/// kiddo's immutable tree over `[f32; 3]`, items are indices into [`FiniteCoords::coords`].
pub(crate) type Tree = ImmutableKdTree<f32, u32, 3, 32>;

/// Scratch copy of the finite points as plain arrays (kiddo's input format), reused between
/// calls. kiddo 5 builds a new tree per call and returns a small `Vec` per query: those are
/// the only allocations left in the outlier filters.
#[derive(Clone, Debug, Default)]
pub(crate) struct FiniteCoords {
    pub coords: Vec<[f32; 3]>,
}

impl FiniteCoords {
    /// Copies the finite points of `input`, in order.
    pub fn load(&mut self, input: &PointCloud) {
        self.coords.clear();
        self.coords.extend(
            input
                .points
                .iter()
                .filter(|p| is_finite(p))
                .map(|p| [p.x, p.y, p.z]),
        );
    }

    /// The tree over the loaded points; `None` when there are none (kiddo needs at least one).
    pub fn tree(&self) -> Option<Tree> {
        (!self.coords.is_empty()).then(|| Tree::new_from_slice(&self.coords))
    }
}
