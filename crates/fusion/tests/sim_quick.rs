//! Simulator -> localizer with the real filter chain and ICP (short, reduced resolution).

use maploc_fusion::driver::{self, DriverParams};
use maploc_fusion::engine::{build_localizer, EngineParams};
use maploc_fusion::{LocalizerParams, Mode};
use maploc_sim::{simulate, SimConfig, TrajectoryKind};

fn ate(est: &[maploc_fusion::PoseEstimate], gt: &[maploc_geom::StampedPose]) -> (f64, f64) {
    let (mut s, mut r, mut n) = (0.0, 0.0, 0usize);
    for (e, g) in est.iter().zip(gt) {
        assert_eq!(e.t, g.t);
        s += (e.t_map_imu.translation.vector - g.pose.translation.vector).norm_squared();
        r += e.t_map_imu.rotation.angle_to(&g.pose.rotation).powi(2);
        n += 1;
    }
    ((s / n as f64).sqrt(), (r / n as f64).sqrt().to_degrees())
}

#[test]
fn figure_eight_small() {
    let cfg = SimConfig::small(TrajectoryKind::Figure8, 4.0);
    let sim = simulate(&cfg).unwrap();
    for mode in [Mode::Eskf, Mode::Thesis] {
        let p = LocalizerParams {
            mode,
            ..Default::default()
        };
        let mut loc =
            build_localizer(&p, &EngineParams::default(), &sim.map, &sim.sequence).unwrap();
        let r = driver::run(
            &mut loc,
            &sim.sequence,
            &DriverParams::default(),
            &mut || 0,
            &mut |_| {},
        );
        let (a, rot) = ate(&r.estimates, &sim.sequence.ground_truth);
        println!(
            "{mode:?}: ATE {:.4} m rot {:.3} deg accepted {} rejected {} lost {} {:?}",
            a,
            rot,
            r.frames_accepted(),
            r.frames_rejected(),
            r.lost_samples(),
            r.stats.rejected_by_reason
        );
        for f in r.frames.iter().take(5) {
            println!(
                "  {} {} {:?} {:?} {:?}",
                f.verdict, f.points_filtered, f.inlier_ratio, f.inlier_rmse, f.nis
            );
        }
    }
}
