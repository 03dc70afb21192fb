//! One VGA depth frame of the furnished room (ray cast + artefacts), and the map sampling.

use criterion::{criterion_group, criterion_main, Criterion};
use maploc_sim::render::Renderer;
use maploc_sim::surface::sample_map;
use maploc_sim::{MapConfig, Scene, SceneKind, SimConfig, Trajectory, TrajectoryKind};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn bench(c: &mut Criterion) {
    let cfg = SimConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let scene = Scene::build(SceneKind::Room, true, &mut rng);
    let tr = Trajectory::new(TrajectoryKind::Figure8, scene.area);
    let pose = tr.pose(2.0) * cfg.t_imu_cam;
    let cam = &cfg.camera;
    let mut r = Renderer::new(cam.width, cam.height, cam.intrinsics());
    let mut cloud = maploc_geom::PointCloud::new();
    let mut fly = Vec::new();
    c.bench_function("render_vga_room_frame", |b| {
        b.iter(|| r.render(&scene, &pose, cam, &mut rng, &mut cloud, &mut fly))
    });
    let map_cfg = MapConfig::default();
    c.bench_function("sample_map_room_2cm", |b| {
        b.iter(|| sample_map(&scene, &map_cfg, &maploc_geom::Pose::identity(), &mut rng))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
