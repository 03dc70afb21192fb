//! The filter chain applied to maps (`[map]`) and camera frames (`[frame]`):
//! NaN removal -> edge filter (organized input only) -> voxel grid -> SOR -> ROR.
//! Every step but NaN removal is optional.

use std::fmt;

use maploc_geom::PointCloud;
use serde::{Deserialize, Serialize};

use super::{
    remove_nan, EdgeFilter, EdgeFilterParams, FilterError, RadiusOutlierRemoval,
    StatisticalOutlierRemoval, VoxelGrid,
};

/// StatisticalOutlierRemoval parameters (PCL `setMeanK`, `setStddevMulThresh`).
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SorParams {
    /// Neighbours averaged per point, count >= 1 (thesis: 50).
    pub mean_k: usize,
    /// Standard deviations above the mean distance beyond which a point is an outlier,
    /// dimensionless >= 0 (thesis: 3).
    pub std_mul: f64,
}

/// RadiusOutlierRemoval parameters (PCL `setRadiusSearch`, `setMinNeighborsInRadius`).
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RorParams {
    /// Search radius, metres > 0 (thesis: 0.06).
    pub radius_m: f32,
    /// Other points required within the radius (the point itself does not count), count
    /// (thesis: 4).
    pub min_neighbors: usize,
}

/// Parameters of a [`FilterChain`]. A step runs iff its field is present (`Some`); NaN
/// removal always runs. In TOML an absent key or table means "step off".
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilterChainParams {
    /// Image-space edge / flying-pixel filter; only applied to organized clouds (camera
    /// frames), skipped for unorganized ones (maps). Default: on, with its defaults.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub edge: Option<EdgeFilterParams>,
    /// VoxelGrid leaf (cube edge), metres > 0. Default 0.05.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub voxel_leaf_m: Option<f32>,
    /// StatisticalOutlierRemoval. Default: off (the edge filter replaces it on frames).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sor: Option<SorParams>,
    /// RadiusOutlierRemoval. Default: off (after a coarse voxel grid it removes nearly all
    /// points: voxel centroids are about one leaf apart).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ror: Option<RorParams>,
}

impl Default for FilterChainParams {
    /// The fast frame chain that keeps the scene: NaN, edge, voxel 0.05 m.
    fn default() -> Self {
        FilterChainParams {
            edge: Some(EdgeFilterParams::default()),
            voxel_leaf_m: Some(0.05),
            sor: None,
            ror: None,
        }
    }
}

impl FilterChainParams {
    /// The thesis code's chain (thesis-digest 4.1, 4.3): voxel 0.1 m, SOR 50 / 3,
    /// ROR 0.06 m / 4, no edge filter. Kept for comparison: ROR leaves almost nothing.
    pub fn thesis() -> Self {
        FilterChainParams {
            edge: None,
            voxel_leaf_m: Some(0.1),
            sor: Some(SorParams {
                mean_k: 50,
                std_mul: 3.0,
            }),
            ror: Some(RorParams {
                radius_m: 0.06,
                min_neighbors: 4,
            }),
        }
    }

    /// The thesis' *working* frame settings (design.md, thesis mode): voxel 0.05 m,
    /// SOR 50 / 3, no ROR, no edge filter.
    pub fn thesis_working() -> Self {
        FilterChainParams {
            edge: None,
            voxel_leaf_m: Some(0.05),
            sor: Some(SorParams {
                mean_k: 50,
                std_mul: 3.0,
            }),
            ror: None,
        }
    }

    /// A map chain that keeps the scene: voxel 0.05 m then SOR 50 / 3, no ROR.
    pub fn map_default() -> Self {
        FilterChainParams::thesis_working()
    }

    /// Checks every present step's values; the error names the field, the value and the rule.
    pub fn validate(&self) -> Result<(), FilterError> {
        let bad = |field: &'static str, value: String, rule: &'static str| {
            Err(FilterError::InvalidParameter { field, value, rule })
        };
        if let Some(e) = &self.edge {
            if !(e.max_inv_depth_step.is_finite() && e.max_inv_depth_step > 0.0) {
                return bad(
                    "edge.max_inv_depth_step",
                    e.max_inv_depth_step.to_string(),
                    "must be a positive finite inverse depth in 1/m",
                );
            }
        }
        if let Some(leaf) = self.voxel_leaf_m {
            if !(leaf.is_finite() && leaf > 0.0 && (1.0f32 / leaf).is_finite()) {
                return bad(
                    "voxel_leaf_m",
                    leaf.to_string(),
                    "must be a positive finite number of metres",
                );
            }
        }
        if let Some(s) = &self.sor {
            if s.mean_k == 0 {
                return bad("sor.mean_k", "0".into(), "must be at least 1 neighbour");
            }
            if !(s.std_mul.is_finite() && s.std_mul >= 0.0) {
                return bad(
                    "sor.std_mul",
                    s.std_mul.to_string(),
                    "must be a finite number of standard deviations >= 0",
                );
            }
        }
        if let Some(r) = &self.ror {
            if !(r.radius_m.is_finite() && r.radius_m > 0.0) {
                return bad(
                    "ror.radius_m",
                    r.radius_m.to_string(),
                    "must be a positive finite number of metres",
                );
            }
        }
        Ok(())
    }
}

/// The steps of the chain, in the order they run.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Step {
    Nan,
    Edge,
    Voxel,
    Sor,
    Ror,
}

impl Step {
    pub fn name(self) -> &'static str {
        match self {
            Step::Nan => "nan",
            Step::Edge => "edge",
            Step::Voxel => "voxel",
            Step::Sor => "sor",
            Step::Ror => "ror",
        }
    }
}

/// Points into and out of one step.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct StepReport {
    pub step: Step,
    pub points_in: usize,
    pub points_out: usize,
}

impl StepReport {
    pub fn name(&self) -> &'static str {
        self.step.name()
    }

    /// Points this step removed (a voxel grid "removes" the points it merges).
    pub fn removed(&self) -> usize {
        self.points_in - self.points_out
    }

    /// Fraction of this step's input it removed, 0..=1 (0 for an empty input).
    pub fn removed_fraction(&self) -> f64 {
        if self.points_in == 0 {
            0.0
        } else {
            self.removed() as f64 / self.points_in as f64
        }
    }
}

const MAX_STEPS: usize = 5;

/// What a [`FilterChain::apply`] did, step by step (only the steps that ran). Fixed-size, so
/// producing it per frame does not allocate.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct FilterReport {
    steps: [StepReport; MAX_STEPS],
    len: usize,
}

impl FilterReport {
    fn new() -> Self {
        FilterReport {
            steps: [StepReport {
                step: Step::Nan,
                points_in: 0,
                points_out: 0,
            }; MAX_STEPS],
            len: 0,
        }
    }

    fn push(&mut self, step: Step, points_in: usize, points_out: usize) {
        self.steps[self.len] = StepReport {
            step,
            points_in,
            points_out,
        };
        self.len += 1;
    }

    /// The steps that ran, in order.
    pub fn steps(&self) -> &[StepReport] {
        &self.steps[..self.len]
    }

    /// The report of `step`, if it ran.
    pub fn step(&self, step: Step) -> Option<&StepReport> {
        self.steps().iter().find(|s| s.step == step)
    }

    pub fn points_in(&self) -> usize {
        self.steps().first().map_or(0, |s| s.points_in)
    }

    pub fn points_out(&self) -> usize {
        self.steps().last().map_or(0, |s| s.points_out)
    }
}

impl fmt::Display for FilterReport {
    /// One line per step: `voxel: 250000 -> 8344 (-241656, 96.7 %)`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, s) in self.steps().iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(
                f,
                "{}: {} -> {} (-{}, {:.1} %)",
                s.name(),
                s.points_in,
                s.points_out,
                s.removed(),
                100.0 * s.removed_fraction()
            )?;
        }
        Ok(())
    }
}

/// The configured filters with their buffers; reuse one per stream (map or frames).
#[derive(Clone, Debug)]
pub struct FilterChain {
    params: FilterChainParams,
    edge: Option<EdgeFilter>,
    voxel: Option<VoxelGrid>,
    sor: Option<StatisticalOutlierRemoval>,
    ror: Option<RorFilter>,
    a: PointCloud,
    b: PointCloud,
}

type RorFilter = RadiusOutlierRemoval;

impl FilterChain {
    /// Builds the chain. Values are used as given: call [`FilterChainParams::validate`] on
    /// parameters from users (the filters have defined but rarely useful behaviour for invalid
    /// values, documented on each).
    pub fn new(params: FilterChainParams) -> Self {
        FilterChain {
            edge: params.edge.map(EdgeFilter::new),
            voxel: params.voxel_leaf_m.map(VoxelGrid::new),
            sor: params
                .sor
                .map(|s| StatisticalOutlierRemoval::new(s.mean_k, s.std_mul)),
            ror: params
                .ror
                .map(|r| RadiusOutlierRemoval::new(r.radius_m, r.min_neighbors)),
            params,
            a: PointCloud::new(),
            b: PointCloud::new(),
        }
    }

    pub fn params(&self) -> &FilterChainParams {
        &self.params
    }

    /// Sizes the buffers for inputs of up to `points` points (a frame's pixels), so that no
    /// later call allocates; `out` of [`FilterChain::apply`] needs the same capacity.
    pub fn reserve(&mut self, points: usize) {
        if let Some(v) = &mut self.voxel {
            v.reserve(points);
        }
        self.a.points.reserve(points);
        self.b.points.reserve(points);
    }

    /// Runs the chain on `input`, writing the (unorganized) result into `out`. Buffers
    /// circulate between the chain and `out`, so repeated calls do not allocate once sized.
    pub fn apply(&mut self, input: &PointCloud, out: &mut PointCloud) -> FilterReport {
        let mut report = FilterReport::new();
        let n = input.len();
        let organized =
            input.is_organized() && input.len() == input.width as usize * input.height as usize;
        let edge = self.edge.as_mut().filter(|_| organized);
        if let Some(voxel) = &mut self.voxel {
            // NaN, edge and voxel steps fused into one pass over the input: the voxel grid skips
            // non-finite points and the edge mask itself, so no intermediate cloud is written.
            let (edges, used) = match edge {
                Some(edge) => {
                    let edges = edge.mark(input);
                    (
                        edges,
                        voxel.apply_masked(input, Some(edge.mask()), &mut self.a),
                    )
                }
                None => (0, voxel.apply_masked(input, None, &mut self.a)),
            };
            let nan = n - used - edges;
            report.push(Step::Nan, n, n - nan);
            if self.edge.is_some() && organized {
                report.push(Step::Edge, n - nan, used);
            }
            report.push(Step::Voxel, used, self.a.len());
        } else {
            match edge {
                Some(edge) => {
                    let (nan, edges) = edge.apply_and_remove_nan(input, &mut self.a);
                    report.push(Step::Nan, n, n - nan);
                    report.push(Step::Edge, n - nan, n - nan - edges);
                }
                None => {
                    let nan = remove_nan(input, &mut self.a);
                    report.push(Step::Nan, n, n - nan);
                }
            }
        }
        // `a` holds the current cloud; each step writes `b` and swaps.
        if let Some(s) = &mut self.sor {
            s.apply(&self.a, &mut self.b);
            report.push(Step::Sor, self.a.len(), self.b.len());
            std::mem::swap(&mut self.a, &mut self.b);
        }
        if let Some(r) = &mut self.ror {
            r.apply(&self.a, &mut self.b);
            report.push(Step::Ror, self.a.len(), self.b.len());
            std::mem::swap(&mut self.a, &mut self.b);
        }
        std::mem::swap(&mut self.a, out);
        report
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::cloud::{Point, NAN_POINT};

    #[test]
    fn toml_round_trip_and_unknown_keys_are_rejected() {
        for p in [FilterChainParams::thesis(), FilterChainParams::default()] {
            let text = toml::to_string(&p).unwrap();
            assert_eq!(
                toml::from_str::<FilterChainParams>(&text).unwrap(),
                p,
                "{text}"
            );
        }
        let err = toml::from_str::<FilterChainParams>("voxel_leaf_m = 0.1\nvoxel = 3\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("unknown field `voxel`"), "{err}");
        let err = toml::from_str::<FilterChainParams>("[sor]\nmean_k = 8\nstd = 1.5\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("unknown field `std`"), "{err}");
        // Absent steps are off; an empty edge table takes the edge defaults.
        let p: FilterChainParams = toml::from_str("[sor]\nmean_k = 8\nstd_mul = 1.5\n").unwrap();
        assert_eq!((p.voxel_leaf_m, p.edge, p.ror), (None, None, None));
        assert_eq!(p.sor.unwrap().mean_k, 8);
        let p: FilterChainParams = toml::from_str("[edge]\nneighbourhood = \"eight\"\n").unwrap();
        let e = p.edge.unwrap();
        assert_eq!(
            (e.max_inv_depth_step, e.neighbourhood),
            (0.02, super::super::Neighbourhood::Eight)
        );
    }

    #[test]
    fn validate_names_the_field() {
        let mut p = FilterChainParams::default();
        assert!(p.validate().is_ok());
        assert!(FilterChainParams::thesis().validate().is_ok());
        p.voxel_leaf_m = Some(-0.1);
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("voxel_leaf_m") && e.contains("-0.1"), "{e}");
        let mut p = FilterChainParams::thesis();
        p.sor.as_mut().unwrap().mean_k = 0;
        assert!(p.validate().unwrap_err().to_string().contains("sor.mean_k"));
        let mut p = FilterChainParams::thesis();
        p.sor.as_mut().unwrap().std_mul = f64::NAN;
        assert!(p
            .validate()
            .unwrap_err()
            .to_string()
            .contains("sor.std_mul"));
        let mut p = FilterChainParams::thesis();
        p.ror.as_mut().unwrap().radius_m = 0.0;
        assert!(p
            .validate()
            .unwrap_err()
            .to_string()
            .contains("ror.radius_m"));
        let mut p = FilterChainParams::default();
        for v in [0.0, -1.0, f32::INFINITY, f32::NAN] {
            p.edge.as_mut().unwrap().max_inv_depth_step = v;
            let e = p.validate().unwrap_err().to_string();
            assert!(e.contains("edge.max_inv_depth_step"), "{e}");
        }
    }

    /// A 20x10 organized frame: a wall at 2 m with a flying pixel and some holes.
    fn frame() -> PointCloud {
        let (w, h) = (20u32, 10u32);
        let mut pts = Vec::new();
        for v in 0..h {
            for u in 0..w {
                let z = 2.0;
                pts.push(Point::new(u as f32 * 0.004, v as f32 * 0.004, z));
            }
        }
        pts[5] = NAN_POINT;
        pts[6] = NAN_POINT;
        pts[55].z = 2.5; // flying pixel: it and its 4 neighbours are edges
        PointCloud::organized(w, h, pts).unwrap()
    }

    #[test]
    fn chain_reports_each_step_in_order() {
        let mut chain = FilterChain::new(FilterChainParams {
            edge: Some(EdgeFilterParams::default()),
            voxel_leaf_m: Some(0.02),
            sor: Some(SorParams {
                mean_k: 3,
                std_mul: 3.0,
            }),
            ror: Some(RorParams {
                radius_m: 0.05,
                min_neighbors: 1,
            }),
        });
        let mut out = PointCloud::new();
        let r = chain.apply(&frame(), &mut out);
        let names: Vec<&str> = r.steps().iter().map(|s| s.name()).collect();
        assert_eq!(names, ["nan", "edge", "voxel", "sor", "ror"]);
        assert_eq!(r.step(Step::Nan).unwrap().removed(), 2);
        assert_eq!(r.step(Step::Edge).unwrap().removed(), 5);
        let v = r.step(Step::Voxel).unwrap();
        assert_eq!(v.points_in, 193);
        // x spans 0..0.076 (4 voxels of 2 cm), y 0..0.036 (2 voxels): 8 voxels, 1 layer.
        assert_eq!(v.points_out, 8);
        for w in r.steps().windows(2) {
            assert_eq!(w[0].points_out, w[1].points_in);
        }
        assert_eq!((r.points_in(), r.points_out()), (200, out.len()));
        assert!(r
            .to_string()
            .starts_with("nan: 200 -> 198 (-2, 1.0 %)\nedge: 198 -> 193"));
    }

    #[test]
    fn fused_voxel_pass_equals_running_the_steps_one_by_one() {
        // A bumpy 40x30 frame with holes: each step separately vs. the chain's fused pass.
        let (w, h) = (40u32, 30u32);
        let pts = (0..w * h)
            .map(|i| {
                let (u, v) = ((i % w) as f32, (i / w) as f32);
                if i % 17 == 3 {
                    return NAN_POINT;
                }
                let z = 1.5 + if (i * 7919) % 23 == 0 { 0.6 } else { 0.0 } + 0.002 * u;
                Point::new((u - 20.0) * z / 525.0, (v - 15.0) * z / 525.0, z)
            })
            .collect();
        let input = PointCloud::organized(w, h, pts).unwrap();
        // One point 20 km out: beyond the packed keys' range (2^20 voxels), so the voxel grid
        // takes its general path.
        let mut far = input.clone();
        far.points[w as usize * 20 + 7].x = 2.0e4;
        // A leaf the grid cannot use (it copies the points).
        let cases = [(&input, 0.01), (&far, 0.01), (&input, 0.0)];
        for (edge, (input, leaf)) in [None, Some(EdgeFilterParams::default())]
            .into_iter()
            .flat_map(|e| cases.iter().map(move |c| (e, *c)))
        {
            let params = FilterChainParams {
                edge,
                voxel_leaf_m: Some(leaf),
                sor: None,
                ror: None,
            };
            let mut fused = PointCloud::new();
            let r = FilterChain::new(params.clone()).apply(input, &mut fused);
            let mut stepwise = PointCloud::new();
            let (nan, edges) = match edge {
                Some(e) => EdgeFilter::new(e).apply_and_remove_nan(input, &mut stepwise),
                None => (remove_nan(input, &mut stepwise), 0),
            };
            let mut expected = PointCloud::new();
            VoxelGrid::new(leaf).apply(&stepwise, &mut expected);
            assert_eq!(fused.points, expected.points, "edge {edge:?}, leaf {leaf}");
            assert_eq!(r.step(Step::Nan).unwrap().removed(), nan);
            assert_eq!(r.step(Step::Edge).map_or(0, |s| s.removed()), edges);
            assert!(nan > 0 && (edge.is_none() || edges > 0));
            assert_eq!(r.step(Step::Voxel).unwrap().points_in, stepwise.len());
        }
    }

    #[test]
    fn unorganized_input_skips_the_edge_step_and_thesis_chain_empties_a_coarse_grid() {
        let flat = PointCloud::from_points(frame().points);
        let mut chain = FilterChain::new(FilterChainParams::thesis());
        let mut out = PointCloud::new();
        let r = chain.apply(&flat, &mut out);
        let names: Vec<&str> = r.steps().iter().map(|s| s.name()).collect();
        assert_eq!(names, ["nan", "voxel", "sor", "ror"]);
        // One 0.1 m voxel holds the whole 8 cm patch... split by the 2.5 m pixel: 2 voxels,
        // and neither has 4 neighbours within 6 cm.
        assert_eq!(r.step(Step::Voxel).unwrap().points_out, 2);
        assert_eq!(out.len(), 0);
    }

    #[test]
    fn buffers_circulate_without_growing() {
        let mut chain = FilterChain::new(FilterChainParams::default());
        let mut out = PointCloud::new();
        let f = frame();
        // Three buffers rotate through the steps: after a few calls each has the largest size.
        for _ in 0..4 {
            chain.apply(&f, &mut out);
        }
        let caps = |c: &FilterChain, o: &PointCloud| {
            let mut v = [
                c.a.points.capacity(),
                c.b.points.capacity(),
                o.points.capacity(),
            ];
            v.sort();
            v
        };
        let before = caps(&chain, &out);
        for _ in 0..3 {
            chain.apply(&f, &mut out);
            assert_eq!(caps(&chain, &out), before);
        }
    }
}
