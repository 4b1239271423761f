//! Writes a synthetic airborne-lidar tile as LAS/LAZ, streaming, for the bounded-memory check
//! of `crease info` and `crease convert` (docs/results.md):
//! `cargo run --release --example synth_lidar -- OUT.laz [POINTS]`.
//! Terrain with gabled buildings at UTM-sized coordinates on a 1 mm grid, with intensity,
//! classification and RGB (point format 7); seeded, so the same arguments give the same file.

use las::point::{Classification, Format};
use las::{Builder, Color, Point, Transform, Writer};
use rand::{Rng, SeedableRng};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = args
        .next()
        .ok_or("usage: synth_lidar OUT.las|OUT.laz [POINTS]")?;
    let n: u64 = args.next().map_or(Ok(1_000_000), |s| s.parse())?;
    let mut b = Builder::from((1, 4));
    b.point_format = Format::new(7)?;
    b.generating_software = "crease synth_lidar".into();
    let (x0, y0) = (512_000.0, 5_400_000.0);
    b.transforms.x = Transform {
        scale: 0.001,
        offset: x0,
    };
    b.transforms.y = Transform {
        scale: 0.001,
        offset: y0,
    };
    b.transforms.z = Transform {
        scale: 0.001,
        offset: 0.0,
    };
    let mut w = Writer::from_path(&out, b.into_header()?)?;
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
    let side = 1000.0;
    for i in 0..n {
        let (u, v): (f64, f64) = (rng.random::<f64>() * side, rng.random::<f64>() * side);
        let ground = 300.0 + 8.0 * (u / 170.0).sin() * (v / 230.0).cos();
        // Gabled roofs on a 50 m block grid, 30 m footprints.
        let (bu, bv) = (u % 50.0, v % 50.0);
        let on_roof = (10.0..40.0).contains(&bu) && (10.0..40.0).contains(&bv);
        let z = if on_roof {
            ground + 12.0 + 4.0 * (1.0 - (bu - 25.0).abs() / 15.0)
        } else {
            ground
        } + rng.random_range(-0.02..0.02);
        let class = if on_roof { 6 } else { 2 };
        let shade = (rng.random::<f64>() * 20000.0) as u16 + if on_roof { 30000 } else { 10000 };
        w.write_point(Point {
            x: x0 + u,
            y: y0 + v,
            z,
            intensity: shade,
            return_number: 1,
            number_of_returns: 1,
            classification: Classification::new(class)?,
            gps_time: Some(i as f64 * 1e-5),
            color: Some(Color::new(shade, shade / 2, shade / 3)),
            ..Default::default()
        })?;
    }
    w.close()?;
    Ok(())
}
