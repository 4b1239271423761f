//! End-to-end tests of the real `crease` binary on generated data in a temp dir.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use crease::core::shapes;

mod common;

fn crease(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_crease"))
        .args(args)
        .output()
        .expect("run crease")
}

fn ok(args: &[&str]) -> String {
    let o = crease(args);
    assert!(
        o.status.success(),
        "crease {args:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn write_obj(path: &Path, m: &crease::core::mesh::TriMesh) {
    let mut s = String::new();
    for v in &m.vertices {
        s += &format!("v {} {} {}\n", v.x, v.y, v.z);
    }
    for f in &m.faces {
        s += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    std::fs::write(path, s).unwrap();
}

struct Fixture {
    _dir: tempfile::TempDir,
    root: PathBuf,
}

impl Fixture {
    fn new() -> Self {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().to_path_buf();
        write_obj(&root.join("sphere.obj"), &shapes::icosphere(1.0, 4));
        write_obj(&root.join("cube.obj"), &shapes::cube(1.0));
        Self { _dir: dir, root }
    }
    fn p(&self, name: &str) -> String {
        self.root.join(name).to_string_lossy().into_owned()
    }
}

fn json(s: &str) -> serde_json::Value {
    serde_json::from_str(s.trim()).unwrap_or_else(|e| panic!("bad JSON {s}: {e}"))
}

#[test]
fn sample_info_convert_round_trip() {
    let f = Fixture::new();
    ok(&[
        "sample",
        &f.p("sphere.obj"),
        "-o",
        &f.p("s.ply"),
        "--points",
        "5000",
        "--seed",
        "3",
    ]);
    let info = json(&ok(&["info", &f.p("s.ply"), "--json"]));
    assert_eq!(info["points"], 5000);
    assert_eq!(info["normals"], true);
    assert_eq!(info["attributes"], serde_json::json!(["nx", "ny", "nz"]));
    let d = info["delta"].as_f64().unwrap();
    assert!(d > 0.005 && d < 0.05, "{d}");
    let max = info["bbox"]["max"][0].as_f64().unwrap();
    assert!(max > 0.95 && max <= 1.0);

    ok(&[
        "convert",
        &f.p("s.ply"),
        &f.p("s.bin"),
        "--out-layout",
        "xyzn",
    ]);
    ok(&["convert", &f.p("s.bin"), &f.p("s.xyz"), "--layout", "xyzn"]);
    ok(&["convert", &f.p("s.xyz"), &f.p("back.ply")]);
    ok(&["convert", &f.p("back.ply"), &f.p("ascii.ply"), "--ascii"]);
    assert!(std::fs::read(f.p("ascii.ply"))
        .unwrap()
        .starts_with(b"ply\nformat ascii 1.0\n"));
    let a = crease::io::read_cloud(Path::new(&f.p("s.ply")), &Default::default()).unwrap();
    let b = crease::io::read_cloud(Path::new(&f.p("ascii.ply")), &Default::default()).unwrap();
    assert_eq!(
        a.positions, b.positions,
        "float text round trip must be exact"
    );
}

#[test]
fn normals_are_recomputed_outward_and_eval_reports_json() {
    let f = Fixture::new();
    ok(&[
        "sample",
        &f.p("cube.obj"),
        "-o",
        &f.p("c.ply"),
        "--points",
        "20000",
        "--noise",
        "1.0",
        "--seed",
        "1",
    ]);
    ok(&["convert", &f.p("c.ply"), &f.p("bare.bin")]);
    ok(&["normals", &f.p("bare.bin"), "-o", &f.p("n.ply")]);
    let c = crease::io::read_cloud(Path::new(&f.p("n.ply")), &Default::default()).unwrap();
    let n = c.normals.unwrap();
    let outward = c.positions.iter().zip(&n).filter(|(p, n)| {
        let axis = p.abs().max_position();
        n[axis] * p[axis].signum() > 0.0
    });
    assert!(outward.count() as f32 / n.len() as f32 > 0.995);

    let r = json(&ok(&[
        "eval",
        &f.p("n.ply"),
        "--reference",
        &f.p("cube.obj"),
        "--json",
    ]));
    for k in ["min", "max", "mean", "std"] {
        assert!(r["d2m"][k].is_f64(), "{r}");
    }
    assert_eq!(r["n_samples"], 8);
    let r2 = json(&ok(&[
        "eval",
        &f.p("sphere.obj"),
        "--reference",
        &f.p("sphere.obj"),
        "--json",
    ]));
    assert!(r2["d2m"]["max"].as_f64().unwrap() < 1e-6);
    assert!(r2["hd"].as_f64().unwrap() < 0.2);
}

#[test]
fn output_is_bit_identical_with_one_or_two_threads() {
    let f = Fixture::new();
    ok(&[
        "sample",
        &f.p("sphere.obj"),
        "-o",
        &f.p("in.ply"),
        "--points",
        "30000",
        "--noise",
        "1.5",
        "--seed",
        "9",
    ]);
    ok(&["convert", &f.p("in.ply"), &f.p("bare.xyz")]);
    ok(&[
        "--threads",
        "1",
        "normals",
        &f.p("in.ply"),
        "-o",
        &f.p("t1.ply"),
    ]);
    ok(&[
        "--threads",
        "2",
        "normals",
        &f.p("in.ply"),
        "-o",
        &f.p("t2.ply"),
    ]);
    assert_eq!(
        std::fs::read(f.p("t1.ply")).unwrap(),
        std::fs::read(f.p("t2.ply")).unwrap()
    );
    let e1 = ok(&[
        "--threads",
        "1",
        "eval",
        &f.p("in.ply"),
        "--reference",
        &f.p("sphere.obj"),
        "--json",
    ]);
    let e2 = ok(&[
        "--threads",
        "2",
        "eval",
        &f.p("in.ply"),
        "--reference",
        &f.p("sphere.obj"),
        "--json",
    ]);
    assert_eq!(e1, e2);
}

fn assert_bad_input(args: &[&str], needle: &str) {
    let o = crease(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "one line expected: {err}"
    );
    assert!(err.contains(needle), "{err} should mention {needle}");
    assert!(!err.contains("panicked"));
}

#[test]
fn malformed_inputs_give_one_line_errors_and_exit_2() {
    let f = Fixture::new();
    std::fs::write(f.p("huge.ply"), "ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n\0\0\0\0").unwrap();
    assert_bad_input(&["info", &f.p("huge.ply")], "huge.ply");
    std::fs::write(f.p("garbage.ply"), "not a ply file at all").unwrap();
    assert_bad_input(&["info", &f.p("garbage.ply")], "garbage.ply");
    std::fs::write(f.p("odd.bin"), [0u8; 13]).unwrap();
    assert_bad_input(&["info", &f.p("odd.bin")], "whole number");
    std::fs::write(f.p("cols.xyz"), "1 2 3\n1 2\n").unwrap();
    assert_bad_input(&["info", &f.p("cols.xyz")], "line 2");
    std::fs::write(f.p("nan.xyz"), "1 2 3\nnan 0 0\n").unwrap();
    assert_bad_input(&["info", &f.p("nan.xyz")], "non-finite");
    assert!(ok(&["info", &f.p("nan.xyz"), "--drop-non-finite", "--json"]).contains("\"points\":1"));
    assert_bad_input(&["info", &f.p("missing.ply")], "missing.ply");
    assert_bad_input(&["info", &f.p("x.las3")], "unsupported extension");
    assert_bad_input(&["info", &f.p("gone.laz")], "gone.laz");
    std::fs::write(
        f.p("short.stl"),
        b"\x00"
            .repeat(80)
            .into_iter()
            .chain([0xff, 0xff, 0xff, 0x7f])
            .collect::<Vec<u8>>(),
    )
    .unwrap();
    assert_bad_input(
        &["eval", &f.p("sphere.obj"), "--reference", &f.p("short.stl")],
        "triangles",
    );
    std::fs::write(f.p("bad.off"), "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n").unwrap();
    assert_bad_input(
        &["eval", &f.p("sphere.obj"), "--reference", &f.p("bad.off")],
        "out of range",
    );
    let o = crease(&["sample", &f.p("sphere.obj"), "-o", &f.p("x.ply")]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn synth_and_mesh_ground_truth_write_sharpness_gt() {
    let f = Fixture::new();
    for shape in ["cubes", "half-pipe", "wedge-3"] {
        ok(&[
            "synth",
            shape,
            "-o",
            &f.p("s.ply"),
            "--points",
            "8000",
            "--noise",
            "1.5",
            "--seed",
            "2",
            "--method",
            "poisson",
        ]);
        let c = crease::io::read_cloud(Path::new(&f.p("s.ply")), &Default::default()).unwrap();
        let gt = c.attribute_f32("sharpness_gt").unwrap();
        assert!((7700..=8000).contains(&c.len()), "{shape}: {}", c.len());
        assert!(gt.iter().all(|s| (0.0..=1.0).contains(s)));
        assert!(
            gt.iter().any(|s| *s > 0.9) && gt.iter().filter(|s| **s == 0.0).count() > 2000,
            "{shape}"
        );
    }
    ok(&[
        "sample",
        &f.p("cube.obj"),
        "-o",
        &f.p("c.ply"),
        "--points",
        "6000",
        "--sharpness-gt",
    ]);
    let c = crease::io::read_cloud(Path::new(&f.p("c.ply")), &Default::default()).unwrap();
    let gt = c.attribute_f32("sharpness_gt").unwrap();
    // On a cube of side 2 with δ ≈ 0.03, the band within 4δ of the 12 edges holds ~20-40%.
    let near = gt.iter().filter(|s| **s > 0.0).count() as f32 / c.len() as f32;
    assert!((0.1..0.5).contains(&near), "{near}");
    let o = crease(&["synth", "torus", "-o", &f.p("x.ply")]);
    assert_eq!(o.status.code(), Some(2));
}

/// The 12 edges of the cube of side 2 at the origin as a curves PLY (`vertex` + `edge`).
fn cube_curves(path: &str, extra_edge: Option<(u32, u32)>) {
    let mut s = String::new();
    let corners: Vec<[f32; 3]> = (0..8)
        .map(|i| {
            let b = |k: u32| if i >> k & 1 == 1 { 1.0 } else { -1.0 };
            [b(0), b(1), b(2)]
        })
        .collect();
    let mut edges: Vec<(u32, u32)> = (0..8u32)
        .flat_map(|i| (0..3).map(move |k| (i, i ^ (1 << k))))
        .filter(|(a, b)| a < b)
        .collect();
    edges.extend(extra_edge);
    s += &format!(
        "ply\nformat ascii 1.0\nelement vertex 8\nproperty double x\nproperty double y\nproperty double z\nelement edge {}\nproperty int vertex1\nproperty int vertex2\nend_header\n",
        edges.len()
    );
    for c in &corners {
        s += &format!("{} {} {}\n", c[0], c[1], c[2]);
    }
    for (a, b) in &edges {
        s += &format!("{a} {b}\n");
    }
    std::fs::write(path, s).unwrap();
}

#[test]
fn sample_takes_ground_truth_from_exact_curves() {
    let f = Fixture::new();
    cube_curves(&f.p("cube.curves.ply"), None);
    let cube = f.p("cube.obj");
    let sample = |extra: &[&str], out: &str| {
        let mut args = vec![
            "sample", &cube, "-o", out, "--points", "6000", "--seed", "3",
        ];
        args.extend_from_slice(extra);
        ok(&args);
        crease::io::read_cloud(Path::new(out), &Default::default()).unwrap()
    };
    let by_mesh = sample(&["--sharpness-gt"], &f.p("m.ply"));
    let curves = f.p("cube.curves.ply");
    let by_curves = sample(&["--curves", &curves], &f.p("k.ply"));
    // A cube's dihedral edges are its 12 curves, so both truths agree point for point.
    let (a, b) = (
        by_mesh.attribute_f32("sharpness_gt").unwrap(),
        by_curves.attribute_f32("sharpness_gt").unwrap(),
    );
    assert_eq!(a.len(), b.len());
    let worst = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max);
    assert!(worst < 1e-5, "{worst}");
    assert!(b.iter().any(|s| *s > 0.9));
    // Only the curves given count: one edge alone marks far fewer points.
    std::fs::write(
        f.p("one.curves.ply"),
        "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nelement edge 1\nproperty int vertex1\nproperty int vertex2\nend_header\n-1 -1 -1\n1 -1 -1\n0 1\n",
    )
    .unwrap();
    let one = sample(&["--curves", &f.p("one.curves.ply")], &f.p("o.ply"));
    // A part without sharp curves (every edge filleted) has an edge element of 0 entries: no
    // point is sharp.
    std::fs::write(
        f.p("none.curves.ply"),
        "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nelement edge 0\nproperty int vertex1\nproperty int vertex2\nend_header\n",
    )
    .unwrap();
    let none = sample(&["--curves", &f.p("none.curves.ply")], &f.p("n.ply"));
    let gt = none.attribute_f32("sharpness_gt").unwrap();
    assert!(gt.iter().all(|s| *s == 0.0));
    let near = |g: &[f32]| g.iter().filter(|s| **s > 0.0).count();
    let n1 = near(one.attribute_f32("sharpness_gt").unwrap());
    assert!(n1 > 0 && n1 * 8 < near(b), "{n1} vs {}", near(b));
    // A curve naming a vertex that does not exist, or a file without edges: one line, exit 2.
    cube_curves(&f.p("bad.curves.ply"), Some((3, 99)));
    let out = f.p("x.ply");
    let bad = f.p("bad.curves.ply");
    let args = [
        "sample",
        &cube[..],
        "-o",
        &out[..],
        "--points",
        "100",
        "--curves",
        &bad[..],
    ];
    assert_bad_input(&args, "beyond the 8 vertices");
    let cloud = f.p("m.ply");
    let args = [
        "sample",
        &cube[..],
        "-o",
        &out[..],
        "--points",
        "100",
        "--curves",
        &cloud[..],
    ];
    assert_bad_input(&args, "no edge element");
}

#[test]
fn dataset_writes_npy_tensors_and_metadata() {
    let f = Fixture::new();
    let dir = f.p("ds");
    let out = ok(&[
        "dataset",
        "sharpness",
        "-o",
        &dir,
        "--points",
        "2000",
        "--per-cloud",
        "10",
        "--noise",
        "0,1.5",
        "--size",
        "16",
        "--mesh",
        &f.p("cube.obj"),
    ]);
    assert!(out.contains("360 rows"), "{out}");
    let meta = json(&std::fs::read_to_string(format!("{dir}/meta.json")).unwrap());
    assert_eq!(meta["representation"], "heightmap");
    assert_eq!(meta["arrays"]["x"], serde_json::json!([360, 1, 16, 16]));
    assert!(meta["sources"]
        .as_array()
        .unwrap()
        .iter()
        .all(|s| s["source"] != "halfpipe"));
    let x = std::fs::read(format!("{dir}/x.npy")).unwrap();
    assert!(x.starts_with(b"\x93NUMPY\x01\x00"));
    let hlen = u16::from_le_bytes([x[8], x[9]]) as usize;
    assert_eq!(x.len(), 10 + hlen + 360 * 256 * 4);
    let o = crease(&[
        "dataset",
        "sharpness",
        "-o",
        &dir,
        "--representation",
        "points",
    ]);
    assert_eq!(o.status.code(), Some(2));
    // Normal angles on the radial grid: 30×30 by default, the contract says how.
    let na = f.p("na");
    let out = ok(&[
        "dataset",
        "sharpness",
        "-o",
        &na,
        "--representation",
        "normal-angles",
        "--sorted",
        "--points",
        "2000",
        "--per-cloud",
        "5",
        "--noise",
        "0",
    ]);
    assert!(
        out.contains("80 rows") && out.contains("(dataset na-v1-"),
        "{out}"
    );
    let meta = json(&std::fs::read_to_string(format!("{na}/meta.json")).unwrap());
    assert_eq!(meta["representation"], "normal-angles");
    assert_eq!(meta["contract"]["sorted"], true);
    assert_eq!(meta["arrays"]["x"], serde_json::json!([80, 1, 30, 30]));
    assert_bad_input(
        &["dataset", "sharpness", "-o", &na, "--sorted"],
        "--sorted applies to --representation normal-angles only",
    );
}

/// Sum of a float32 `.npy` array.
fn npy_sum(path: &str) -> f64 {
    let b = std::fs::read(path).unwrap();
    let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
    b[10 + hlen..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64)
        .sum()
}

#[test]
fn dataset_takes_ground_truth_from_curves_beside_a_mesh_dir_s_meshes() {
    let f = Fixture::new();
    let parts = f.p("parts");
    std::fs::create_dir(&parts).unwrap();
    std::fs::copy(f.p("cube.obj"), format!("{parts}/cube.obj")).unwrap();
    let build = |out: &str, meshes: &[&str]| {
        let mut args = vec![
            "dataset",
            "sharpness",
            "-o",
            out,
            "--points",
            "3000",
            "--per-cloud",
            "300",
            "--noise",
            "0",
            "--size",
            "16",
        ];
        args.extend_from_slice(meshes);
        ok(&args);
        npy_sum(&format!("{out}/y.npy"))
    };
    let (a, b) = (f.p("ds-a"), f.p("ds-b"));
    let dihedral = build(&a, &["--mesh-dir", &parts]);
    // One edge of the cube as the exact curves: the cube's rows lose most of their positives.
    std::fs::write(
        format!("{parts}/cube.curves.ply"),
        "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nelement edge 1\nproperty int vertex1\nproperty int vertex2\nend_header\n-1 -1 -1\n1 -1 -1\n0 1\n",
    )
    .unwrap();
    let curves = build(&b, &["--mesh-dir", &parts]);
    assert!(curves < dihedral - 1.0, "{curves} vs {dihedral}");
    let empty = f.p("empty");
    std::fs::create_dir(&empty).unwrap();
    assert_bad_input(
        &["dataset", "sharpness", "-o", &a, "--mesh-dir", &empty],
        "holds no .obj meshes",
    );
}

#[test]
fn smooth_segment_and_edges_run_on_a_noisy_cube() {
    let f = Fixture::new();
    let (cube, s) = (f.p("cube.ply"), f.p("cube-s.ply"));
    let seed = ["--seed", "2", "--noise", "1"];
    ok(&[
        &["sample", &f.p("cube.obj"), "-o", &cube, "--points", "8000"],
        &seed[..],
    ]
    .concat());
    ok(&["sharpness", &cube, "-o", &s]);
    let read = |p: &str| {
        crease::io::read_cloud(Path::new(p), &crease::io::ReadOptions::default()).unwrap()
    };
    let input = read(&s);

    // Every shipped model, whatever its representation, fires on the cube's edges and not on
    // its faces (sample --sharpness-gt marks which is which).
    ok(&[
        &[
            "sample",
            &f.p("cube.obj"),
            "-o",
            &f.p("gt.ply"),
            "--points",
            "8000",
        ],
        &seed[..],
        &["--sharpness-gt"],
    ]
    .concat());
    let gt_cloud = read(&f.p("gt.ply"));
    let gt = gt_cloud.attribute_f32("sharpness_gt").unwrap();
    for model in [
        "sharpness-hm-stn",
        "sharpness-hm-stn-cad",
        "sharpness-na-cnn",
        "sharpness-hm-cadgen",
    ] {
        let m = f.p(&format!("{model}.ply"));
        ok(&["sharpness", &f.p("gt.ply"), "-o", &m, "--model", model]);
        let got = read(&m);
        let s = got.attribute_f32("sharpness").unwrap();
        let mean = |edge: bool| {
            let v: Vec<f32> = (0..s.len())
                .filter(|&i| (gt[i] > 0.75) == edge && (edge || gt[i] == 0.0))
                .map(|i| s[i])
                .collect();
            v.iter().sum::<f32>() / v.len() as f32
        };
        let (on, off) = (mean(true), mean(false));
        assert!(
            on > 0.35 && off < 0.15,
            "{model}: on edges {on}, on faces {off}"
        );
    }

    // The default field is refined from the faces: 0 where a neighbourhood is one face;
    // `--no-refine` (the last of the two flags wins) gives the network's output alone.
    let (d, raw) = (f.p("default.ply"), f.p("raw.ply"));
    ok(&["sharpness", &f.p("gt.ply"), "-o", &d]);
    ok(&[
        "sharpness",
        &f.p("gt.ply"),
        "-o",
        &raw,
        "--refine",
        "--no-refine",
    ]);
    let (d, raw) = (read(&d), read(&raw));
    let (sd, sr) = (
        d.attribute_f32("sharpness").unwrap(),
        raw.attribute_f32("sharpness").unwrap(),
    );
    let faces: Vec<usize> = (0..gt.len()).filter(|&i| gt[i] == 0.0).collect();
    let zeros = |s: &[f32]| faces.iter().filter(|&&i| s[i] == 0.0).count();
    assert!(
        zeros(sd) > faces.len() / 2 && zeros(sr) < zeros(sd),
        "face points at exactly 0: refined {}, network {}, of {}",
        zeros(sd),
        zeros(sr),
        faces.len()
    );

    // smooth: the input points first and in order, then the edge points (edge = 1).
    ok(&["smooth", &s, "-o", &f.p("smooth.ply")]);
    let out = read(&f.p("smooth.ply"));
    assert!(out.len() > input.len(), "no points were placed on edges");
    let edge = match out.attribute("edge").expect("edge column") {
        crease::core::cloud::AttrData::U32(v) => v.clone(),
        other => panic!("edge column {other:?}"),
    };
    assert!(edge[..input.len()].iter().all(|&e| e == 0));
    assert!(edge[input.len()..].iter().all(|&e| e == 1));
    let moved = input
        .positions
        .iter()
        .zip(&out.positions)
        .map(|(a, b)| a.distance(*b))
        .fold(0.0f32, f32::max);
    assert!(moved > 0.0 && moved < 0.2, "largest move {moved}");
    ok(&[
        "smooth",
        &s,
        "-o",
        &f.p("planes.ply"),
        "--method",
        "local-planes",
        "--no-edge-points",
    ]);
    assert_eq!(read(&f.p("planes.ply")).len(), input.len());

    // segment: a patch per point, several patches.
    ok(&["segment", &s, "-o", &f.p("seg.ply")]);
    let seg = read(&f.p("seg.ply"));
    let patches = seg.attribute("patch").expect("patch column");
    let k = (0..patches.len())
        .map(|i| patches.get_f32(i) as u32)
        .max()
        .unwrap()
        + 1;
    assert!((2..=50).contains(&k), "{k} patches on a cube");

    // edges: PLY with vertex + edge elements, or OBJ polylines.
    ok(&["edges", &s, "-o", &f.p("g.ply"), "--ascii"]);
    let text = std::fs::read_to_string(f.p("g.ply")).unwrap();
    assert!(text.contains("element edge") && text.contains("property int vertex1"));
    assert!(text.contains("property uchar corner"));
    ok(&["edges", &s, "-o", &f.p("g.obj")]);
    let obj = std::fs::read_to_string(f.p("g.obj")).unwrap();
    assert!(obj.lines().any(|l| l.starts_with("l ")), "no polylines");
    ok(&["edges", &s, "-o", &f.p("t.obj"), "--method", "trace"]);
    let traced = std::fs::read_to_string(f.p("t.obj")).unwrap();
    assert!(
        traced.lines().any(|l| l.starts_with("l ")),
        "trace: no polylines"
    );
    assert_ne!(obj, traced, "--method was not passed on");

    assert_bad_input(&["edges", &s, "-o", &f.p("g.xyz")], ".ply or .obj");
    assert_bad_input(
        &["smooth", &s, "-o", &f.p("x.ply"), "--s-min", "2"],
        "--s-min",
    );
    assert_bad_input(
        &["smooth", &f.p("nope.ply"), "-o", &f.p("x.ply")],
        "nope.ply",
    );
}

/// Runs crease and returns its peak resident memory in MiB (VmHWM, polled from /proc).
fn peak_rss_mib(args: &[&str]) -> f64 {
    let mut child = Command::new(env!("CARGO_BIN_EXE_crease"))
        .args(args)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let status = format!("/proc/{}/status", child.id());
    let mut peak_kib = 0u64;
    loop {
        if let Ok(s) = std::fs::read_to_string(&status) {
            if let Some(v) = s.lines().find_map(|l| l.strip_prefix("VmHWM:")) {
                let kib = v.trim().trim_end_matches("kB").trim().parse().unwrap_or(0);
                peak_kib = peak_kib.max(kib);
            }
        }
        if let Some(st) = child.try_wait().unwrap() {
            assert!(st.success(), "crease {args:?} failed");
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    peak_kib as f64 / 1024.0
}

#[test]
fn laz_streams_through_info_and_convert_in_bounded_memory() {
    let f = Fixture::new();
    let (small, big) = (f.p("small.laz"), f.p("big.laz"));
    common::write_lidar(Path::new(&small), 200_000);
    common::write_lidar(Path::new(&big), 6_000_000);
    let info = json(&ok(&["info", &big, "--json"]));
    assert_eq!(info["points"], 6_000_000);
    assert_eq!(info["header"]["kind"], "las");
    assert_eq!(info["header"]["point_format"], 7);
    assert_eq!(info["header"]["scale"][0], 0.001);
    assert_eq!(info["delta_sample"], 200_000);
    let d = info["delta"].as_f64().unwrap();
    assert!((0.2..0.6).contains(&d), "delta {d} of a 0.5 m grid");
    // Thirty times the points, the same memory: each command's peak stays under a bound
    // that the whole 6M-point cloud (over 150 MiB as f32 columns alone) could not fit in.
    for (src, tag) in [(&small, "s"), (&big, "b")] {
        let las_out = f.p(&format!("{tag}.las"));
        let ply_out = f.p(&format!("{tag}.ply"));
        let peaks = [
            peak_rss_mib(&["info", src]),
            peak_rss_mib(&["convert", src, &las_out]),
            peak_rss_mib(&["convert", src, &ply_out]),
        ];
        for p in peaks {
            assert!(p < 140.0, "{src}: peak RSS {p:.0} MiB ({peaks:?})");
        }
    }
    // LAZ -> LAS -> LAZ keeps every record; LAS -> PLY keeps the grid, so PLY -> LAS is exact.
    let back = f.p("back.laz");
    ok(&["convert", &f.p("s.las"), &back]);
    let a = json(&ok(&["info", &small, "--json"]));
    let b = json(&ok(&["info", &back, "--json"]));
    assert_eq!(a["bbox"], b["bbox"]);
    assert_eq!(a["attributes"], b["attributes"]);
    let again = f.p("again.las");
    ok(&["convert", &f.p("s.ply"), &again]);
    let c = json(&ok(&["info", &again, "--json"]));
    assert_eq!(c["header"]["scale"], a["header"]["scale"]);
    assert_eq!(c["header"]["offset"], a["header"]["offset"]);
    assert_eq!(c["bbox"], a["bbox"]);
    // PLY output of a georeferenced cloud writes double x y z.
    let head = std::fs::read(f.p("s.ply")).unwrap();
    let head = String::from_utf8_lossy(&head[..400]);
    assert!(head.contains("property double x"), "{head}");
}

#[test]
fn smoothing_a_las_scan_keeps_its_world_coordinates() {
    let f = Fixture::new();
    let las_in = f.p("tile.las");
    common::write_lidar(Path::new(&las_in), 20_000);
    let out = f.p("smoothed.laz");
    ok(&["project", &las_in, "-o", &out, "--radius", "3"]);
    let a = json(&ok(&["info", &las_in, "--json"]));
    let b = json(&ok(&["info", &out, "--json"]));
    assert_eq!(b["points"], 20_000);
    for k in 0..2 {
        let (lo_a, lo_b) = (
            a["bbox"]["min"][k].as_f64().unwrap(),
            b["bbox"]["min"][k].as_f64().unwrap(),
        );
        // Projection moves points by millimetres, not by the 5e6 of the origin.
        assert!((lo_a - lo_b).abs() < 0.5, "axis {k}: {lo_a} vs {lo_b}");
    }
    assert_eq!(b["header"]["offset"], a["header"]["offset"]);
    let attrs = b["attributes"].as_array().unwrap();
    for col in ["nx", "intensity", "red"] {
        assert!(attrs.iter().any(|v| v == col), "{col} missing: {attrs:?}");
    }
}

#[test]
fn render_draws_deterministic_pictures_and_names_what_is_missing() {
    let f = Fixture::new();
    let cloud = f.p("cubes.ply");
    ok(&[
        "synth", "cubes", "-o", &cloud, "--points", "5000", "--seed", "3",
    ]);
    let (a, b) = (f.p("a.png"), f.p("b.png"));
    ok(&[
        "render", &cloud, "-o", &a, "--color", "normal", "--size", "640x480",
    ]);
    ok(&[
        "render", &cloud, "-o", &b, "--color", "normal", "--size", "640x480",
    ]);
    let (pa, pb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert_eq!(pa, pb, "the same input gives the same picture");
    assert_eq!(&pa[..8], b"\x89PNG\r\n\x1a\n");
    // 640x480 in the IHDR chunk.
    assert_eq!(&pa[16..24], &[0, 0, 2, 128, 0, 0, 1, 224]);
    let d2m = f.p("d2m.png");
    ok(&[
        "render",
        &cloud,
        "-o",
        &d2m,
        "--color",
        "d2m",
        "--reference",
        &f.p("cube.obj"),
    ]);
    assert_ne!(std::fs::read(&d2m).unwrap(), pa);
    assert_bad_input(
        &["render", &cloud, "-o", &d2m, "--color", "d2m"],
        "--reference",
    );
    assert_bad_input(
        &["render", &cloud, "-o", &d2m, "--color", "patch"],
        "'patch'",
    );
    assert_bad_input(
        &["render", &cloud, "-o", &d2m, "--size", "10x10"],
        "out of range",
    );
    assert_bad_input(&["render", &cloud, "-o", &f.p("x.jpg")], ".png");
}

#[test]
fn progress_bars_draw_on_a_terminal_only_and_quiet_silences_them() {
    let f = Fixture::new();
    let src = f.p("tile.laz");
    common::write_lidar(Path::new(&src), 1_100_000);
    let out = f.p("tile.ply");
    // Not a terminal: nothing on stderr.
    let o = crease(&["convert", &src, &out]);
    assert!(o.status.success());
    assert!(
        o.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // A pseudo-terminal through util-linux `script`, where it exists.
    if Command::new("script").arg("--version").output().is_err() {
        eprintln!("no `script` here; the terminal half of this test is skipped");
        return;
    }
    let bin = env!("CARGO_BIN_EXE_crease");
    let tty = |extra: &str| {
        let cmd = format!("{bin} {extra} convert {src} {out}");
        let o = Command::new("script")
            .args(["-qfec", &cmd, "/dev/null"])
            .output()
            .unwrap();
        assert!(o.status.success(), "{cmd}");
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    assert!(tty("").contains("converting"), "a bar on a terminal");
    assert!(!tty("--quiet").contains("converting"), "--quiet draws none");
}

#[test]
fn e57_scans_report_their_header_and_convert_in_world_coordinates() {
    let f = Fixture::new();
    let src = f.p("scan.e57");
    std::fs::write(&src, common::two_scan_e57()).unwrap();
    let info = json(&ok(&["info", &src, "--json"]));
    assert_eq!(info["points"], 100);
    assert_eq!(info["header"]["kind"], "e57");
    let scans = info["header"]["scans"].as_array().unwrap();
    assert_eq!(scans.len(), 2);
    assert_eq!(scans[1]["has_pose"], true);
    assert_eq!(scans[0]["normals"], true);
    // The posed scan sits 1000 m away: the bbox spans both, in world units.
    assert!(info["bbox"]["max"][0].as_f64().unwrap() > 999.0, "{info}");
    let text = ok(&["info", &src]);
    assert!(text.contains("e57:        2 scans"), "{text}");
    let las_out = f.p("scan.laz");
    ok(&["convert", &src, &las_out]);
    let back = json(&ok(&["info", &las_out, "--json"]));
    assert_eq!(back["points"], 100);
    // LAS from E57 lands on a 10 µm grid about the first point.
    for corner in ["min", "max"] {
        for k in 0..3 {
            let (a, b) = (
                info["bbox"][corner][k].as_f64().unwrap(),
                back["bbox"][corner][k].as_f64().unwrap(),
            );
            assert!((a - b).abs() <= 1e-5, "{corner}[{k}]: {a} vs {b}");
        }
    }
    // Truncated: one line naming the file.
    let bytes = common::two_scan_e57();
    let cut = f.p("cut.e57");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    assert_bad_input(&["info", &cut], "cut.e57");
    assert_bad_input(&["convert", &cut, &f.p("x.ply")], "cut.e57");
    let las_cut = f.p("cut.laz");
    let full = std::fs::read(&las_out).unwrap();
    std::fs::write(&las_cut, &full[..full.len() * 2 / 3]).unwrap();
    assert_bad_input(&["info", &las_cut], "cut.laz");
    assert_bad_input(&["convert", &src, &f.p("x.e57")], "unsupported extension");
}

/// The 12 edges of the cube [-1, 1]³ as a curves PLY (the format training/cadgen writes).
fn write_cube_curves(path: &Path) {
    let c = [-1.0f32, 1.0];
    let mut v = Vec::new();
    for &x in &c {
        for &y in &c {
            for &z in &c {
                v.push([x, y, z]);
            }
        }
    }
    let mut e = Vec::new();
    for i in 0..8usize {
        for j in i + 1..8 {
            let diff = (0..3).filter(|&k| v[i][k] != v[j][k]).count();
            if diff == 1 {
                e.push((i, j));
            }
        }
    }
    let mut s = format!(
        "ply\nformat ascii 1.0\nelement vertex 8\nproperty double x\nproperty double y\n\
         property double z\nelement edge {}\nproperty int vertex1\nproperty int vertex2\nend_header\n",
        e.len()
    );
    for p in &v {
        s += &format!("{} {} {}\n", p[0], p[1], p[2]);
    }
    for (a, b) in &e {
        s += &format!("{a} {b}\n");
    }
    std::fs::write(path, s).unwrap();
}

#[test]
fn eval_sharpness_scores_fields_against_the_curves_side_by_side() {
    let f = Fixture::new();
    let parts = f.root.join("parts");
    std::fs::create_dir(&parts).unwrap();
    write_obj(&parts.join("0000001.obj"), &shapes::cube(1.0));
    write_cube_curves(&parts.join("0000001.curves.ply"));
    let report = f.p("report.json");
    let out = ok(&[
        "eval-sharpness",
        "--parts",
        &parts.to_string_lossy(),
        "--mesh",
        &f.p("sphere.obj"),
        "--model",
        "pca",
        "--model",
        "sharpness-hm-stn",
        "--points",
        "4000",
        "--noise",
        "0,1.5",
        "--json",
        &report,
    ]);
    assert!(out.contains("| parts (1) | 0 | pca |"), "{out}");
    let r = json(&std::fs::read_to_string(&report).unwrap());
    let cases = r["cases"].as_array().unwrap();
    // Cube and sphere, two noise levels each.
    assert_eq!(cases.len(), 4);
    for c in cases {
        for field in ["pca", "sharpness-hm-stn"] {
            let s = &c["fields"][field];
            for k in ["recall", "fpr"] {
                let v = s[k].as_f64().unwrap();
                assert!((0.0..=1.0).contains(&v), "{k} {v}");
            }
            assert!(s["rmse"].as_f64().unwrap() >= 0.0);
        }
    }
    // The cube has sharp points (about 12 edges × 2δ wide), all convex; the sphere has none.
    assert!(cases[0]["fields"]["pca"]["sharp"].as_u64().unwrap() > 200);
    assert_eq!(cases[0]["fields"]["pca"]["sharp_concave"].as_u64(), Some(0));
    assert_eq!(cases[2]["fields"]["pca"]["sharp"].as_u64().unwrap(), 0);
    assert!(r["summary"]["parts"]["0"]["pca"]["recall"].is_number());
    // The half-pipe's truth is its analytic rims (a regression: it was scored as all zero).
    let out = ok(&["eval-sharpness", "--half-pipe", "--model", "pca"]);
    let row = out.lines().find(|l| l.starts_with("| pca |")).unwrap();
    let mean: f64 = row.split('|').nth(2).unwrap().trim().parse().unwrap();
    assert!(
        (0.3..1.5).contains(&mean),
        "PCA half-pipe mean SSE ratio {mean}: {out}"
    );
    // A virtual scan from three viewpoints sees the cube's edges too.
    let scanned = f.p("scan.json");
    ok(&[
        "eval-sharpness",
        "--parts",
        &parts.to_string_lossy(),
        "--scan-views",
        "3",
        "--model",
        "pca",
        "--points",
        "3000",
        "--noise",
        "1",
        "--json",
        &scanned,
    ]);
    let r = json(&std::fs::read_to_string(&scanned).unwrap());
    assert_eq!(r["settings"]["scan_views"].as_u64(), Some(3));
    let s = &r["cases"][0]["fields"]["pca"];
    assert_eq!(s["points"].as_u64(), Some(3000));
    assert!(s["sharp"].as_u64().unwrap() > 100, "{s}");
    // Refined near creases, the clean cube's field is nearer the truth (measured: recall
    // 0.852 → 0.980, RMSE 0.230δ → 0.165δ), and the dump holds both fields per point.
    let refined = f.p("refined.json");
    let dump = f.root.join("dump");
    ok(&[
        "eval-sharpness",
        "--parts",
        &parts.to_string_lossy(),
        "--model",
        "sharpness-hm-cadgen-cut",
        "--model",
        "sharpness-hm-cadgen-cut+refine",
        "--points",
        "4000",
        "--noise",
        "0",
        "--json",
        &refined,
        "--dump",
        &dump.to_string_lossy(),
    ]);
    let r = json(&std::fs::read_to_string(&refined).unwrap());
    let (raw, fine) = (
        &r["cases"][0]["fields"]["sharpness-hm-cadgen-cut"],
        &r["cases"][0]["fields"]["sharpness-hm-cadgen-cut+refine"],
    );
    let num = |s: &serde_json::Value, k: &str| s[k].as_f64().unwrap();
    assert!(
        num(fine, "recall") > num(raw, "recall") + 0.05,
        "{raw} {fine}"
    );
    assert!(num(fine, "rmse") < num(raw, "rmse"), "{raw} {fine}");
    let dumped = dump.join("0000001.n0.ply").to_string_lossy().into_owned();
    let info = json(&ok(&["info", &dumped, "--json"]));
    let text = info.to_string();
    for column in [
        "sharpness_gt",
        "s_sharpness_hm_cadgen_cut",
        "s_sharpness_hm_cadgen_cut_refine",
    ] {
        assert!(text.contains(column), "{column}: {text}");
    }
    // A folder without parts is a usage error that says how to make one.
    let o = crease(&["eval-sharpness", "--parts", &f.root.to_string_lossy()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("generate.py"));
}

fn ply_points(path: &str) -> usize {
    let out = ok(&["info", path, "--json"]);
    json(&out)["points"].as_u64().unwrap() as usize
}

/// Asserts that the .xyz texts `a` and `b` hold the same positions, line by line, over the
/// shorter one (normals are re-normalised on reading, so only positions compare exactly).
fn same_positions(a: &str, b: &str) {
    let xyz = |l: &str| l.split(' ').take(3).collect::<Vec<_>>().join(" ");
    for (i, (x, y)) in a.lines().zip(b.lines()).enumerate() {
        assert_eq!(xyz(x), xyz(y), "line {i}");
    }
}

#[test]
fn upsample_keeps_the_input_first_and_counts_exactly_with_a_factor() {
    let f = Fixture::new();
    ok(&[
        "sample",
        &f.p("sphere.obj"),
        "-o",
        &f.p("s.ply"),
        "--points",
        "1500",
        "--method",
        "poisson",
    ]);
    let n = ply_points(&f.p("s.ply"));
    ok(&[
        "upsample",
        &f.p("s.ply"),
        "-o",
        &f.p("x4.ply"),
        "--factor",
        "4",
    ]);
    assert_eq!(ply_points(&f.p("x4.ply")), 4 * n);
    // Read and upsampled in tiles of 300 points: the same bytes, and no tile files left.
    for (input, extra) in [("s.ply", None), ("s.bin", Some("xyzn"))] {
        if let Some(layout) = extra {
            ok(&[
                "convert",
                &f.p("s.ply"),
                &f.p(input),
                "--out-layout",
                layout,
            ]);
        }
        let mut args = vec!["upsample", &f.p(input)]
            .into_iter()
            .map(String::from)
            .collect::<Vec<_>>();
        if let Some(layout) = extra {
            args.extend(["--layout".into(), layout.into()]);
        }
        for (tile, out) in [("300", "t.ply"), ("0", "w.ply")] {
            let mut a = args.clone();
            a.extend([
                "-o".into(),
                f.p(out),
                "--factor".into(),
                "4".into(),
                "--tile".into(),
                tile.into(),
            ]);
            ok(&a.iter().map(String::as_str).collect::<Vec<_>>());
        }
        let (t, w) = (
            std::fs::read(f.p("t.ply")).unwrap(),
            std::fs::read(f.p("w.ply")).unwrap(),
        );
        assert!(t == w, "{input}: tiled and whole outputs differ");
        let left: Vec<_> = std::fs::read_dir(&f.root)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains(".tiles"))
            .collect();
        assert!(left.is_empty(), "{left:?}");
    }
    ok(&[
        "upsample",
        &f.p("s.ply"),
        "-o",
        &f.p("smooth.ply"),
        "--sharpness",
    ]);
    assert_eq!(ply_points(&f.p("smooth.ply")), 17 * n);
    let info = json(&ok(&["info", &f.p("smooth.ply"), "--json"]));
    let attrs = info["attributes"].to_string();
    assert!(
        attrs.contains("nx") && attrs.contains("sharpness"),
        "{attrs}"
    );
    // The input points come first, unchanged.
    ok(&["convert", &f.p("s.ply"), &f.p("s.xyz")]);
    ok(&["convert", &f.p("x4.ply"), &f.p("x4.xyz")]);
    let a = std::fs::read_to_string(f.p("s.xyz")).unwrap();
    let b = std::fs::read_to_string(f.p("x4.xyz")).unwrap();
    same_positions(&a, &b);
    assert_eq!(b.lines().count(), 4 * n);
    // New points lie near the sphere.
    let e = json(&ok(&[
        "eval",
        &f.p("x4.ply"),
        "--reference",
        &f.p("sphere.obj"),
        "--json",
    ]));
    assert!(e["d2m"]["max"].as_f64().unwrap() < 0.05, "{e}");
    // Bad input: a factor out of range; an output format it cannot write, which fails before
    // the work and leaves nothing behind.
    for (factor, out, needle) in [
        ("0", "y.ply", "--factor 0"),
        ("1000", "y.ply", "1 to 256"),
        ("4", "y.obj", ".ply, .bin, .xyz"),
        ("4", "no/such/y.ply", "does not exist; create it first"),
    ] {
        let args = [
            "upsample",
            &f.p("s.ply"),
            "-o",
            &f.p(out),
            "--factor",
            factor,
        ];
        assert_bad_input(&args, needle);
    }
    assert!(!f.root.join("y.obj").exists());
    // The streamed output reads back whole in another format too.
    ok(&[
        "upsample",
        &f.p("s.ply"),
        "-o",
        &f.p("x4s.xyz"),
        "--factor",
        "4",
    ]);
    let c = std::fs::read_to_string(f.p("x4s.xyz")).unwrap();
    assert_eq!(c.lines().count(), 4 * n);
    same_positions(&b, &c);
    std::fs::write(f.p("few.xyz"), "0 0 0\n1 0 0\n0 1 0\n1 1 0\n").unwrap();
    let o = crease(&["upsample", &f.p("few.xyz"), "-o", &f.p("y.ply")]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("at least 50"), "{err}");
}

#[test]
fn eval_upsample_scores_the_model_and_the_baseline_and_dataset_upsample_writes_pairs() {
    let f = Fixture::new();
    let report = f.p("up.json");
    let out = ok(&[
        "eval-upsample",
        "--mesh",
        &f.p("sphere.obj"),
        "--points",
        "512",
        "--factor",
        "4",
        "--json",
        &report,
    ]);
    assert!(out.contains("| 4× | b0 |"), "{out}");
    let r = json(&std::fs::read_to_string(&report).unwrap());
    let rows = r["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for row in rows {
        assert_eq!(row["points"].as_u64(), Some(4 * 512));
        assert!(row["cd"].as_f64().unwrap() > 0.0 && row["p2f"].as_f64().unwrap() >= 0.0);
        let halves = row["cd_to_truth"].as_f64().unwrap() + row["cd_from_truth"].as_f64().unwrap();
        assert!((halves - row["cd"].as_f64().unwrap()).abs() < 1e-9, "{row}");
        assert!(row["cd_shared"].as_f64().unwrap() > 0.0, "{row}");
    }
    // The jet baseline and the sampling floor: a fresh sample lies on the mesh; jets of chords
    // of the sphere land near it too, closer than the chords (B0) do.
    let out = ok(&[
        "eval-upsample",
        "--mesh",
        &f.p("sphere.obj"),
        "--points",
        "512",
        "--factor",
        "4",
        "--method",
        "b0",
        "--method",
        "b1",
        "--method",
        "floor",
        "--json",
        &report,
    ]);
    assert!(out.contains("| 4× | floor |"), "{out}");
    let r = json(&std::fs::read_to_string(&report).unwrap());
    let p2f = |m: &str| {
        r["rows"]
            .as_array()
            .unwrap()
            .iter()
            .find(|row| row["method"] == m)
            .unwrap()["p2f"]
            .as_f64()
            .unwrap()
    };
    assert!(p2f("floor") < 1e-3 && p2f("b1") < p2f("b0"), "{r}");
    // Sharpness super-resolution on a cube: the refined and the recomputed field, both scored
    // on the same upsampled points.
    let out = ok(&[
        "eval-upsample",
        "--mesh",
        &f.p("cube.obj"),
        "--points",
        "2000",
        "--factor",
        "4",
        "--sharpness-sr",
        "sharpness-hm-stn",
        "--json",
        &report,
    ]);
    assert!(
        out.contains("| refined |") && out.contains("| recomputed |"),
        "{out}"
    );
    let r = json(&std::fs::read_to_string(&report).unwrap());
    let rows = r["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for row in rows {
        assert_eq!(row["score"]["points"].as_u64(), Some(4 * 2000), "{row}");
        let sse = row["score"]["sse_ratio"].as_f64().unwrap();
        assert!(sse > 0.0 && sse < 1.0, "{row}");
    }
    assert_bad_input(
        &[
            "eval-upsample",
            "--mesh",
            &f.p("cube.obj"),
            "--method",
            "b0",
            "--sharpness-sr",
            "sharpness-hm-stn",
        ],
        "super-resolution models only",
    );
    ok(&[
        "dataset",
        "upsample",
        "-o",
        &f.p("pairs"),
        "--mesh",
        &f.p("sphere.obj"),
        "--densities",
        "600",
        "--per-cloud",
        "10",
        "--size",
        "16",
    ]);
    let meta = json(&std::fs::read_to_string(f.root.join("pairs/meta.json")).unwrap());
    assert_eq!(meta["arrays"]["y"], serde_json::json!([10, 1, 16, 16]));
    assert_eq!(meta["contract"]["name"], "sparse-heightmap");
    assert_bad_input(
        &[
            "dataset",
            "upsample",
            "-o",
            &f.p("p2"),
            "--densities",
            "600",
        ],
        "needs meshes",
    );
}

#[test]
fn sheets_smooth_without_a_field_and_eval_splits_d2m_by_distance_to_the_curves() {
    let f = Fixture::new();
    cube_curves(&f.p("cube.curves.ply"), None);
    let cube = f.p("cube.obj");
    for (noise, out) in [("0", "clean.ply"), ("1.5", "noisy.ply")] {
        ok(&[
            "sample",
            &cube,
            "-o",
            &f.p(out),
            "--points",
            "20000",
            "--noise",
            noise,
            "--seed",
            "2",
        ]);
    }
    // Bare points: the method computes normals and reads no sharpness.
    ok(&["convert", &f.p("noisy.ply"), &f.p("bare.bin")]);
    ok(&[
        "smooth",
        &f.p("bare.bin"),
        "-o",
        &f.p("sheets.ply"),
        "--method",
        "sheets",
        "--iterations",
        "3",
    ]);
    let out = crease::io::read_cloud(Path::new(&f.p("sheets.ply")), &Default::default()).unwrap();
    assert!(
        out.attribute("sharpness").is_none(),
        "no field was computed"
    );
    assert!(out.len() > 20_000, "no edge points");
    let score = |path: &str| {
        json(&ok(&[
            "eval",
            path,
            "--reference",
            &cube,
            "--clean",
            &f.p("clean.ply"),
            "--json",
        ]))["features"]
            .clone()
    };
    let (before, after) = (score(&f.p("noisy.ply")), score(&f.p("sheets.ply")));
    let near = |r: &serde_json::Value| r["bins"][0]["d2m_mean"].as_f64().unwrap();
    assert_eq!(before["bins"].as_array().unwrap().len(), 3);
    assert!(near(&after) < 0.5 * near(&before), "{before} -> {after}");
    let e = &after["edge_points"];
    assert!(e["count"].as_u64().unwrap() > 100, "{e}");
    assert!(e["distance_mean"].as_f64().unwrap() < 1.0, "{e}");
    assert!(e["coverage"].as_f64().unwrap() > 0.3, "{e}");
    assert_eq!(before["edge_points"]["count"], 0);
    // The clean cloud must hold the evaluated points' sources.
    assert_bad_input(
        &[
            "eval",
            &f.p("clean.ply"),
            "--reference",
            &cube,
            "--clean",
            &f.p("sheets.ply"),
        ],
        "fewer than",
    );
}

#[test]
fn points_with_degenerate_neighbourhoods_stay_put_and_are_counted() {
    let f = Fixture::new();
    // A noisy plane, 12 copies of one point and a line of 30 points, far apart.
    let mut xyz = String::new();
    for i in 0..40 {
        for j in 0..40 {
            let z = (((i * 7919 + j * 104_729) % 1000) as f32 / 1000.0 - 0.5) * 0.01;
            xyz += &format!("{} {} {z}\n", i as f32 * 0.05, j as f32 * 0.05);
        }
    }
    for _ in 0..12 {
        xyz += "50 50 50\n";
    }
    for k in 0..30 {
        xyz += &format!("{} -40 0\n", -40.0 + k as f32 * 0.05);
    }
    std::fs::write(f.p("in.xyz"), &xyz).unwrap();
    let o = crease(&[
        "smooth",
        &f.p("in.xyz"),
        "-o",
        &f.p("out.ply"),
        "--method",
        "sheets",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("note: 42 points were left unmoved"), "{err}");
    let read = |p: &str| crease::io::read_cloud(Path::new(p), &Default::default()).unwrap();
    let (inp, out) = (read(&f.p("in.xyz")), read(&f.p("out.ply")));
    assert_eq!(&out.positions[1600..1642], &inp.positions[1600..1642]);
    assert!(
        out.positions[..1600] != inp.positions[..1600],
        "the plane was smoothed"
    );
    assert!(out.positions.iter().all(|p| p.is_finite()));
}
