//! Whitespace-separated text: x y z, optionally nx ny nz, optionally sharpness.

use std::fmt::Write;

use glam::DVec3;

use crate::core::cloud::{AttrData, Georef, PointCloud};

/// Parses text with 3, 6 or 7 numbers per line; `#` starts a comment line. Coordinates are
/// read in f64; a cloud farther from the origin than its own size (survey coordinates such as
/// UTM, where f32 steps are decimetres) gets a centred georef, so no precision is lost.
pub fn parse(bytes: &[u8]) -> Result<PointCloud, String> {
    let text = std::str::from_utf8(bytes).map_err(|e| format!("not UTF-8 text: {e}"))?;
    let mut cols = 0usize;
    let mut world = Vec::new();
    let mut nrm = Vec::new();
    let mut sharp = Vec::new();
    let mut vals = [0f64; 7];
    for (ln, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut k = 0;
        for tok in line
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|t| !t.is_empty())
        {
            if k == 7 {
                return Err(format!("line {}: more than 7 columns", ln + 1));
            }
            vals[k] = tok
                .parse()
                .map_err(|_| format!("line {}: '{tok}' is not a number", ln + 1))?;
            k += 1;
        }
        if !matches!(k, 3 | 6 | 7) {
            return Err(format!("line {}: {k} columns; expected 3, 6 or 7", ln + 1));
        }
        if cols == 0 {
            cols = k;
        } else if k != cols {
            return Err(format!(
                "line {}: {k} columns, but earlier lines have {cols}",
                ln + 1
            ));
        }
        world.push(DVec3::new(vals[0], vals[1], vals[2]));
        if k >= 6 {
            nrm.push(DVec3::new(vals[3], vals[4], vals[5]).as_vec3());
        }
        if k == 7 {
            sharp.push(vals[6] as f32);
        }
    }
    let mut cloud = from_world(&world);
    if cols >= 6 {
        cloud.normals = Some(nrm);
    }
    if cols == 7 {
        cloud
            .set_attribute("sharpness", AttrData::F32(sharp))
            .map_err(|e| e.to_string())?;
    }
    Ok(cloud)
}

/// The cloud of world coordinates `world`: plain f32 positions near the origin, else f32
/// offsets from a centred georef.
fn from_world(world: &[DVec3]) -> PointCloud {
    let lo = world.iter().fold(DVec3::INFINITY, |a, b| a.min(*b));
    let hi = world.iter().fold(DVec3::NEG_INFINITY, |a, b| a.max(*b));
    let far = lo.is_finite()
        && hi.is_finite()
        && ((lo + hi) * 0.5).abs().max_element() > (hi - lo).max_element();
    if !far {
        return PointCloud::from_positions(world.iter().map(|w| w.as_vec3()).collect());
    }
    let g = Georef::centred(lo, hi, None);
    let mut cloud = PointCloud::from_positions(world.iter().map(|w| g.local(*w)).collect());
    cloud.georef = Some(g);
    cloud
}

/// Serialises `cloud` as text: 3 columns, 6 with normals, 7 with normals and sharpness.
pub fn to_bytes(cloud: &PointCloud) -> Result<Vec<u8>, String> {
    let sharp = cloud.attribute("sharpness");
    if sharp.is_some() && cloud.normals.is_none() {
        return Err(
            "xyz stores sharpness only after normals; compute normals first or write .ply".into(),
        );
    }
    let mut s = String::with_capacity(cloud.len() * 40);
    for (i, p) in cloud.positions.iter().enumerate() {
        let _ = match cloud.georef {
            Some(g) => {
                let w = g.world(*p);
                write!(s, "{} {} {}", w.x, w.y, w.z)
            }
            None => write!(s, "{} {} {}", p.x, p.y, p.z),
        };
        if let Some(n) = &cloud.normals {
            let _ = write!(s, " {} {} {}", n[i].x, n[i].y, n[i].z);
        }
        if let Some(a) = sharp {
            let _ = write!(s, " {}", a.get_f32(i));
        }
        s.push('\n');
    }
    Ok(s.into_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    #[test]
    fn regression_utm_coordinates_keep_their_millimetres() {
        // Read as f32, 4123456.5396 became 4123456.5: every point of a 2 m survey patch moved
        // by up to 25 cm, and δ came out 0.
        let text = "512346.2739 4123456.5396 250.0008\n512345.0819 4123456.0331 250.0013\n\
                    512346.6312 4123457.8124 249.9987\n";
        let want = [
            [512346.2739, 4123456.5396, 250.0008],
            [512345.0819, 4123456.0331, 250.0013],
            [512346.6312, 4123457.8124, 249.9987],
        ];
        let cloud = parse(text.as_bytes()).unwrap();
        assert!(cloud.georef.is_some());
        let back = parse(&to_bytes(&cloud).unwrap()).unwrap();
        for c in [&cloud, &back] {
            for (i, w) in want.iter().enumerate() {
                let err = (c.world(i) - DVec3::from_array(*w)).abs().max_element();
                assert!(err < 1e-6, "point {i}: {} against {w:?}", c.world(i));
            }
        }
    }

    #[test]
    fn a_cloud_near_the_origin_keeps_plain_positions() {
        let cloud = parse(b"0.5 -1.25 2\n1 0 0.125\n").unwrap();
        assert!(cloud.georef.is_none());
        assert_eq!(cloud.positions[0], Vec3::new(0.5, -1.25, 2.0));
    }
}
