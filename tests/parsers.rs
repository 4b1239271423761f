//! Property tests for every reader: arbitrary and mutated bytes never panic, and clouds
//! round-trip exactly through each writer.

use crease::core::cloud::{AttrData, Georef, PointCloud, Quantum};
use crease::io::{bin, e57, las, obj, off, ply, stl, xyz, BinLayout};
use glam::{DVec3, Vec3};
use proptest::prelude::*;

mod common;

/// A small LAS/LAZ file at UTM-sized coordinates.
fn valid_las(compressed: bool) -> Vec<u8> {
    let q = Quantum {
        scale: DVec3::splat(0.01),
        offset: DVec3::new(300_000.0, 5_000_000.0, 0.0),
    };
    let g = Georef::centred(
        DVec3::new(300_000.0, 5_000_000.0, 0.0),
        DVec3::new(300_010.0, 5_000_010.0, 5.0),
        Some(q),
    );
    let mut c = PointCloud::from_positions(
        (0..40)
            .map(|i| Vec3::new(i as f32 * 0.1, 0.5, 0.25))
            .collect(),
    );
    c.georef = Some(g);
    c.normals = Some(vec![Vec3::Z; 40]);
    c.set_attribute("sharpness", AttrData::F32(vec![0.5; 40]))
        .unwrap();
    las::to_bytes(&c, compressed).unwrap()
}

#[test]
fn e57_scans_merge_with_their_poses_applied_to_points_and_normals() {
    let c = e57::parse(&common::two_scan_e57()).unwrap();
    assert_eq!(c.len(), 100);
    // Scan 0 as written; scan 1 turned (x, y) -> (-y, x) and moved.
    assert!((c.world(0) - DVec3::new(1.0, 0.0, 0.5)).length() < 1e-5);
    assert!(
        (c.world(50) - DVec3::new(1000.0, 2001.0, 30.5)).length() < 1e-4,
        "{}",
        c.world(50)
    );
    let n = c.normals.as_ref().unwrap();
    assert!((n[0] - Vec3::X).length() < 1e-5);
    assert!((n[50] - Vec3::Y).length() < 1e-5, "{}", n[50]);
    assert!(c.attribute("intensity").is_some());
}

fn cloud_strategy() -> impl Strategy<Value = PointCloud> {
    (1usize..40, any::<bool>(), any::<bool>()).prop_flat_map(|(n, normals, attrs)| {
        (
            prop::collection::vec(prop::array::uniform3(-1e6f32..1e6), n),
            prop::collection::vec(prop::array::uniform3(-1f32..1.0), n),
            prop::collection::vec(0f32..1.0, n),
            prop::collection::vec(0u32..1000, n),
        )
            .prop_map(move |(p, nr, s, patch)| {
                let mut c =
                    PointCloud::from_positions(p.into_iter().map(Vec3::from_array).collect());
                if normals {
                    c.normals = Some(nr.into_iter().map(Vec3::from_array).collect());
                }
                if attrs {
                    c.set_attribute("sharpness", AttrData::F32(s)).unwrap();
                    c.set_attribute("patch", AttrData::U32(patch)).unwrap();
                }
                c
            })
    })
}

fn valid_ply(ascii: bool) -> Vec<u8> {
    let mut c = PointCloud::from_positions(vec![Vec3::ONE, Vec3::X, Vec3::Y]);
    c.normals = Some(vec![Vec3::Z; 3]);
    c.set_attribute("sharpness", AttrData::F32(vec![0.0, 0.5, 1.0]))
        .unwrap();
    ply::to_bytes(&c, ascii)
}

/// An edge graph (feature curves) as `crease edges` writes it.
fn valid_graph_ply(ascii: bool) -> Vec<u8> {
    let points = [Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Z];
    let g = crease::io::graph::GraphView {
        points: &points,
        normals: &[Vec3::Z; 4],
        corner: &[true, false, false, true],
        edges: &[[0, 1], [1, 2], [2, 3]],
    };
    crease::io::graph::to_ply(&g, ascii)
}

#[test]
fn edge_graphs_read_back_their_segments() {
    for ascii in [false, true] {
        let p = ply::parse(&valid_graph_ply(ascii)).unwrap();
        assert_eq!(p.edges, Some(vec![[0, 1], [1, 2], [2, 3]]), "ascii {ascii}");
        assert_eq!(p.cloud.len(), 4);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
        let _ = las::parse(&bytes);
        let _ = e57::parse(&bytes);
        let _ = ply::parse(&bytes);
        let _ = bin::parse(&bytes, BinLayout::Xyzn);
        let _ = xyz::parse(&bytes);
        let _ = obj::parse(&bytes);
        let _ = off::parse(&bytes);
        let _ = stl::parse(&bytes);
    }

    #[test]
    fn text_like_bytes_never_panic(s in "[ -~\n]{0,400}") {
        let _ = xyz::parse(s.as_bytes());
        let _ = obj::parse(s.as_bytes());
        let _ = off::parse(format!("OFF\n{s}").as_bytes());
        let _ = stl::parse(format!("solid x\n{s}").as_bytes());
        let _ = ply::parse(format!("ply\nformat ascii 1.0\n{s}").as_bytes());
    }

    #[test]
    fn mutated_ply_never_panics(ascii in any::<bool>(), graph in any::<bool>(), edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8), cut in any::<prop::sample::Index>()) {
        let mut b = if graph { valid_graph_ply(ascii) } else { valid_ply(ascii) };
        for (i, v) in edits {
            let k = i.index(b.len());
            b[k] = v;
        }
        let keep = cut.index(b.len() + 1);
        let _ = ply::parse(&b);
        let _ = ply::parse(&b[..keep]);
    }

    #[test]
    fn mutated_las_laz_and_e57_never_panic(kind in 0usize..3, edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8), cut in any::<prop::sample::Index>()) {
        let mut b = match kind {
            0 => valid_las(false),
            1 => valid_las(true),
            _ => common::two_scan_e57(),
        };
        let keep = cut.index(b.len() + 1);
        let _ = las::parse(&b[..keep]);
        let _ = e57::parse(&b[..keep]);
        for (i, v) in edits {
            let k = i.index(b.len());
            b[k] = v;
        }
        let _ = las::parse(&b);
        let _ = e57::parse(&b);
    }

    #[test]
    fn las_round_trips_world_coordinates_and_columns(c in cloud_strategy(), compressed in any::<bool>()) {
        let back = las::parse(&las::to_bytes(&c, compressed).unwrap()).unwrap();
        prop_assert_eq!(back.len(), c.len());
        let reach = c.positions.iter().fold(1e-6f64, |m, p| m.max(p.abs().max_element() as f64));
        for i in 0..c.len() {
            // f32 positions about a centred origin: exact to the grid, within f32 of the extent.
            prop_assert!((back.world(i) - c.positions[i].as_dvec3()).abs().max_element() <= reach * 1e-7);
        }
        prop_assert_eq!(&back.normals, &c.normals);
        prop_assert_eq!(back.attribute("sharpness"), c.attribute("sharpness"));
        prop_assert_eq!(back.attribute("patch"), c.attribute("patch"));
    }

    #[test]
    fn announced_counts_are_checked(count in any::<u64>(), ascii in any::<bool>(), props in 0usize..4) {
        let fmt = if ascii { "ascii" } else { "binary_big_endian" };
        let mut h = format!("ply\nformat {fmt} 1.0\nelement vertex {count}\n");
        for p in ["x", "y", "z"].iter().take(props) {
            h += &format!("property double {p}\n");
        }
        h += "element face 7\nproperty list uchar int vertex_indices\nend_header\n1 2 3\n";
        let _ = ply::parse(h.as_bytes());
        let mut o = format!("OFF\n{count} {count} 0\n");
        o += "0 0 0\n";
        let _ = off::parse(o.as_bytes());
    }

    #[test]
    fn ply_round_trips(c in cloud_strategy(), ascii in any::<bool>()) {
        let back = ply::parse(&ply::to_bytes(&c, ascii)).unwrap().cloud;
        prop_assert_eq!(back, c);
    }

    #[test]
    fn bin_and_xyz_round_trip(c in cloud_strategy()) {
        let layout = if c.normals.is_some() { BinLayout::Xyzn } else { BinLayout::Xyz };
        let back = bin::parse(&bin::to_bytes(&c, layout).unwrap(), layout).unwrap();
        prop_assert_eq!(&back.positions, &c.positions);
        prop_assert_eq!(&back.normals, &c.normals);
        if let Ok(text) = xyz::to_bytes(&c) {
            let back = xyz::parse(&text).unwrap();
            prop_assert_eq!(back.len(), c.len());
            // Exact near the origin; a cloud far from it gets a georef, within f32 of its extent.
            let reach = c.positions.iter().fold(1e-6f64, |m, p| m.max(p.abs().max_element() as f64));
            for i in 0..c.len() {
                prop_assert!((back.world(i) - c.positions[i].as_dvec3()).abs().max_element() <= reach * 1e-7);
            }
            if back.georef.is_none() {
                prop_assert_eq!(&back.positions, &c.positions);
            }
            prop_assert_eq!(&back.normals, &c.normals);
            prop_assert_eq!(back.attribute("sharpness"), c.attribute("sharpness"));
        }
    }

    #[test]
    fn chunked_ply_and_bin_read_what_a_whole_parse_reads(c in cloud_strategy(), max in 1usize..17) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.ply");
        let bytes = ply::to_bytes(&c, false);
        std::fs::write(&path, &bytes).unwrap();
        let whole = ply::parse(&bytes).unwrap().cloud;
        match ply::PlyChunks::open(&path).unwrap() {
            Some(mut r) => {
                prop_assert_eq!(r.count(), c.len());
                // The header says what the points will: `upsample` picks its path by it.
                prop_assert_eq!(r.has_normals(), whole.normals.is_some());
                let mut got = PointCloud::default();
                let mut first = true;
                while let Some(chunk) = r.next_chunk(max).unwrap() {
                    prop_assert!(chunk.len() <= max);
                    if first {
                        got = chunk;
                        first = false;
                    } else {
                        got.concat(chunk).unwrap();
                    }
                }
                prop_assert_eq!(got, whole);
            }
            // Signed integer columns (`patch` is written as int) are typed by their values.
            None => prop_assert!(c.attribute("patch").is_some()),
        }
        let layout = if c.normals.is_some() { BinLayout::Xyzn } else { BinLayout::Xyz };
        let path = dir.path().join("c.bin");
        let bytes = bin::to_bytes(&c, layout).unwrap();
        std::fs::write(&path, &bytes).unwrap();
        let mut r = bin::BinChunks::open(&path, layout).unwrap();
        prop_assert_eq!(r.has_normals(), c.normals.is_some());
        let mut got = Vec::new();
        while let Some(chunk) = r.next_chunk(max).unwrap() {
            got.extend(chunk.positions);
        }
        prop_assert_eq!(got, bin::parse(&bytes, layout).unwrap().positions);
    }

    #[test]
    fn mutated_or_cut_files_read_in_chunks_never_panic(edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..8), cut in any::<prop::sample::Index>(), max in 1usize..5) {
        let dir = tempfile::tempdir().unwrap();
        let mut b = valid_ply(false);
        for (i, v) in edits {
            let k = i.index(b.len());
            b[k] = v;
        }
        let keep = cut.index(b.len() + 1);
        let path = dir.path().join("m.ply");
        std::fs::write(&path, &b[..keep]).unwrap();
        if let Ok(Some(mut r)) = ply::PlyChunks::open(&path) {
            while let Ok(Some(_)) = r.next_chunk(max) {}
        }
        if let Ok(mut r) = bin::BinChunks::open(&path, BinLayout::Xyz) {
            while let Ok(Some(_)) = r.next_chunk(max) {}
        }
    }
}
