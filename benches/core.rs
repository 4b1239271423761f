//! Throughput of the geometry core on this machine: PLY read MB/s, kNN queries/s, MLS
//! projections/s, radial grids/s, heightmaps/s and ray casts/s (all cores, rayon).
//! Run: cargo bench --bench core

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use glam::Vec3;
use rayon::prelude::*;

use crease::core::cloud::PointCloud;
use crease::core::mesh::MeshIndex;
use crease::core::mls::{Scratch, Surface};
use crease::core::sampling::{sample_poisson, sample_uniform};
use crease::core::shapes;
use crease::core::spatial::{delta, KdTree};
use crease::io::ply;
use crease::local::grid::{self, GridParams, RadialGrid};
use crease::local::heightmap::{self, Frame, HeightmapParams};

struct Data {
    cloud: PointCloud,
    normals: Vec<Vec3>,
    tree: KdTree,
    delta: f32,
}

/// Poisson-disk samples: about 20 neighbours within 3δ, as on an even scan.
fn data(n: usize) -> Data {
    let cloud = sample_poisson(&shapes::icosphere(1.0, 5), n, 1);
    let normals = cloud.normals.clone().unwrap();
    let tree = KdTree::new(&cloud.positions);
    let delta = delta(&cloud.positions, &tree);
    Data {
        cloud,
        normals,
        tree,
        delta,
    }
}

/// A typed vertex for the plain ply-rs-bw reader, the fast path's competitor.
#[derive(Default)]
struct TypedVertex([f32; 6]);

impl ply_rs_bw::ply::PropertyAccess for TypedVertex {
    fn new() -> Self {
        Self::default()
    }
    fn set_float(&mut self, name: &str, v: f32) -> ply_rs_bw::ply::PropertyAccessResult {
        let k = match name {
            "x" => 0,
            "y" => 1,
            "z" => 2,
            "nx" => 3,
            "ny" => 4,
            "nz" => 5,
            _ => return ply_rs_bw::ply::PropertyAccessResult::Ignored,
        };
        self.0[k] = v;
        ply_rs_bw::ply::PropertyAccessResult::Set
    }
}

fn bench_ply(c: &mut Criterion) {
    let cloud = sample_uniform(&shapes::icosphere(1.0, 3), 1_000_000, 1);
    let bytes = ply::to_bytes(&cloud, false);
    let mut g = c.benchmark_group("ply_read");
    g.sample_size(10);
    g.throughput(Throughput::Bytes(bytes.len() as u64));
    g.bench_function("crease_fast_path_1M_xyz_nxnynz", |b| {
        b.iter(|| ply::parse(&bytes).unwrap())
    });
    g.bench_function("ply_rs_bw_typed_1M_xyz_nxnynz", |b| {
        b.iter(|| {
            let p = ply_rs_bw::parser::Parser::<TypedVertex>::new();
            let ply = p.read_ply(&mut std::io::Cursor::new(&bytes)).unwrap();
            ply.payload["vertex"].len()
        })
    });
    g.finish();
}

fn bench_queries(c: &mut Criterion) {
    let d = data(100_000);
    let q: Vec<Vec3> = d.cloud.positions.iter().step_by(10).copied().collect();
    let mut g = c.benchmark_group("knn");
    g.sample_size(10);
    g.throughput(Throughput::Elements(q.len() as u64));
    for k in [1usize, 30] {
        g.bench_with_input(BenchmarkId::new("k", k), &k, |b, &k| {
            b.iter(|| q.par_iter().map(|p| d.tree.knn(*p, k).len()).sum::<usize>())
        });
    }
    g.finish();

    let surf = Surface::new(&d.cloud.positions, &d.normals, &d.tree, 3.0 * d.delta);
    let mean_nbrs = |r: f32| {
        d.cloud
            .positions
            .iter()
            .map(|p| d.tree.within(*p, r).len())
            .sum::<usize>() as f64
            / d.cloud.len() as f64
    };
    eprintln!(
        "neighbours within 3δ: {:.1}; within 8δ: {:.1}",
        mean_nbrs(3.0 * d.delta),
        mean_nbrs(8.0 * d.delta)
    );
    let mut g = c.benchmark_group("mls");
    g.sample_size(10);
    g.throughput(Throughput::Elements(d.cloud.len() as u64));
    g.bench_function("project_r3delta_5iter", |b| {
        b.iter(|| {
            d.cloud
                .positions
                .par_iter()
                .zip(&d.normals)
                .map_init(Scratch::default, |s, (p, n)| {
                    surf.project(*p, *n, s).point.x
                })
                .sum::<f32>()
        })
    });
    g.finish();

    let params = GridParams::new(8.0 * d.delta);
    let pts: Vec<usize> = (0..d.cloud.len()).step_by(50).collect();
    let mut g = c.benchmark_group("radial_grid");
    g.sample_size(10);
    g.throughput(Throughput::Elements(pts.len() as u64));
    g.bench_function("30x30_R8delta", |b| {
        b.iter(|| {
            pts.par_iter()
                .map_init(
                    || (grid::spoke_scratch(), RadialGrid::default()),
                    |(s, out), &i| {
                        grid::unfold_into(
                            &surf,
                            d.cloud.positions[i],
                            d.normals[i],
                            &params,
                            s,
                            out,
                        );
                        out.points[899].x
                    },
                )
                .sum::<f32>()
        })
    });
    g.finish();

    // r = 8δ holds well over 100 neighbours, so the cap of 100 applies (§5.2.1.1).
    let hp = HeightmapParams::new(8.0 * d.delta, 100);
    let pts: Vec<usize> = (0..d.cloud.len()).step_by(5).collect();
    let mut g = c.benchmark_group("heightmap");
    g.sample_size(10);
    g.throughput(Throughput::Elements(pts.len() as u64));
    g.bench_function("sparse_64x64_100nbrs", |b| {
        b.iter(|| {
            pts.par_iter()
                .map_init(
                    || (heightmap::Scratch::default(), vec![0f32; 64 * 64]),
                    |(s, out), &i| {
                        let f = Frame::new(d.cloud.positions[i], d.normals[i], 0.0);
                        heightmap::sparse_into(
                            &d.cloud.positions,
                            Some(&d.normals),
                            &d.tree,
                            i,
                            &f,
                            &hp,
                            s,
                            out,
                        );
                        out[2080]
                    },
                )
                .sum::<f32>()
        })
    });
    g.finish();
}

fn bench_rays(c: &mut Criterion) {
    let mesh = MeshIndex::new(shapes::icosphere(1.0, 6)).unwrap();
    let d = data(2_000);
    let hp = HeightmapParams {
        size: 64,
        ..HeightmapParams::new(0.05, 100)
    };
    let mut g = c.benchmark_group("raycast");
    g.sample_size(10);
    g.throughput(Throughput::Elements((d.cloud.len() * 64 * 64) as u64));
    g.bench_function("dense_heightmap_two_sided_80k_tris", |b| {
        b.iter(|| {
            d.cloud
                .positions
                .par_iter()
                .zip(&d.normals)
                .map_init(
                    || vec![0f32; 64 * 64],
                    |out, (p, n)| {
                        heightmap::dense_into(
                            &mesh,
                            &Frame::new(*p, *n, 0.0),
                            &hp,
                            2.0,
                            0.0,
                            out,
                            None,
                        );
                        out[100]
                    },
                )
                .sum::<f32>()
        })
    });
    g.finish();
}

criterion_group!(benches, bench_ply, bench_queries, bench_rays);
criterion_main!(benches);
