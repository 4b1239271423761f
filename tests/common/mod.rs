//! Fixtures shared by the integration tests: scanner files made with the format crates.
#![allow(dead_code)]

pub mod pg;
pub mod s3;

use std::path::Path;

/// Writes `n` points of a lidar-like tile (UTM coordinates, 1 mm grid, RGB) as LAS/LAZ.
pub fn write_lidar(path: &Path, n: u64) {
    use las::point::{Classification, Format};
    use las::{Builder, Color, Point, Transform, Writer};
    let mut b = Builder::from((1, 4));
    b.point_format = Format::new(7).unwrap();
    b.transforms.x = Transform {
        scale: 0.001,
        offset: 512_000.0,
    };
    b.transforms.y = Transform {
        scale: 0.001,
        offset: 5_400_000.0,
    };
    b.transforms.z = Transform {
        scale: 0.001,
        offset: 0.0,
    };
    let mut w = Writer::from_path(path, b.into_header().unwrap()).unwrap();
    for i in 0..n {
        let (u, v) = ((i % 2000) as f64 * 0.5, (i / 2000) as f64 * 0.5);
        w.write_point(Point {
            x: 512_000.0 + u + 0.0004 * (i % 7) as f64,
            y: 5_400_000.0 + v,
            z: 300.0 + (u / 40.0).sin() * 3.0,
            intensity: (i % 60_000) as u16,
            return_number: 1,
            number_of_returns: 1,
            classification: Classification::Ground,
            gps_time: Some(i as f64),
            color: Some(Color::new(1000, 2000, 3000)),
            ..Default::default()
        })
        .unwrap();
    }
    w.close().unwrap();
}

/// A two-scan E57 file: scan 0 at the origin, scan 1 posed (turned 90° about z, moved to
/// (1000, 2000, 30)); both with intensity and `nor:` normals (+x in each scan's frame).
pub fn two_scan_e57() -> Vec<u8> {
    use ::e57::{
        E57Writer, Extension, Quaternion, Record, RecordDataType, RecordName, RecordValue,
        Transform, Translation,
    };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scan.e57");
    let mut w = E57Writer::from_file(&path, "crease-test").unwrap();
    w.register_extension(Extension::new(
        "nor",
        "http://www.libe57.org/E57_NOR_surface_normals.txt",
    ))
    .unwrap();
    let normal = |n: &str| Record {
        name: RecordName::Unknown {
            namespace: "nor".into(),
            name: n.into(),
        },
        data_type: RecordDataType::F32,
    };
    let proto = || {
        vec![
            Record::CARTESIAN_X_F64,
            Record::CARTESIAN_Y_F64,
            Record::CARTESIAN_Z_F64,
            Record::INTENSITY_UNIT_F32,
            normal("normalX"),
            normal("normalY"),
            normal("normalZ"),
        ]
    };
    let h = std::f64::consts::FRAC_1_SQRT_2;
    for (scan, pose) in [
        (0, None),
        (
            1,
            Some(Transform {
                rotation: Quaternion {
                    w: h,
                    x: 0.0,
                    y: 0.0,
                    z: h,
                },
                translation: Translation {
                    x: 1000.0,
                    y: 2000.0,
                    z: 30.0,
                },
            }),
        ),
    ] {
        let mut pc = w.add_pointcloud(&format!("scan-{scan}"), proto()).unwrap();
        pc.set_transform(pose);
        for i in 0..50 {
            let t = i as f64 * 0.01;
            pc.add_point(vec![
                RecordValue::Double(1.0 + t),
                RecordValue::Double(t),
                RecordValue::Double(0.5),
                RecordValue::Single(0.5),
                RecordValue::Single(1.0),
                RecordValue::Single(0.0),
                RecordValue::Single(0.0),
            ])
            .unwrap();
        }
        pc.finalize().unwrap();
    }
    w.finalize().unwrap();
    drop(w);
    std::fs::read(&path).unwrap()
}
