//! Point cloud type: positions and normals as separate arrays plus named per-point columns.

use glam::{DVec3, Vec3};
use thiserror::Error;

/// Errors from building or validating a point cloud.
#[derive(Debug, Error, PartialEq)]
pub enum CloudError {
    /// A coordinate is NaN or infinite.
    #[error("point {index} has a non-finite coordinate; remove it or pass --drop-non-finite")]
    NonFinite {
        /// Index of the first such point.
        index: usize,
    },
    /// A column's length does not match the number of points.
    #[error("attribute '{name}' has {got} values for {expected} points")]
    LengthMismatch {
        /// Name.
        name: String,
        /// What was expected.
        expected: usize,
        /// What was found.
        got: usize,
    },
    /// The cloud has no points.
    #[error("the cloud has no points; check that the file holds vertex data")]
    Empty,
}

/// The values of one per-point attribute column.
#[derive(Debug, Clone, PartialEq)]
pub enum AttrData {
    /// 32-bit float values (e.g. `sharpness`).
    F32(Vec<f32>),
    /// 32-bit unsigned values (e.g. `patch`, `edge`).
    U32(Vec<u32>),
}

impl AttrData {
    /// Number of values in the column.
    pub fn len(&self) -> usize {
        match self {
            AttrData::F32(v) => v.len(),
            AttrData::U32(v) => v.len(),
        }
    }
    /// True when the column has no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The value at `i` as f32.
    pub fn get_f32(&self, i: usize) -> f32 {
        match self {
            AttrData::F32(v) => v[i],
            AttrData::U32(v) => v[i] as f32,
        }
    }
    fn retain(&mut self, keep: &[bool]) {
        match self {
            AttrData::F32(v) => retain_mask(v, keep),
            AttrData::U32(v) => retain_mask(v, keep),
        }
    }
}

/// A named per-point column.
#[derive(Debug, Clone, PartialEq)]
pub struct Attribute {
    /// Column name as written to PLY.
    pub name: String,
    /// Column values, one per point.
    pub data: AttrData,
}

/// What to do with points that have NaN or infinite coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NonFinitePolicy {
    /// Fail with [`CloudError::NonFinite`].
    #[default]
    Error,
    /// Drop such points and report how many were dropped.
    Drop,
}

/// A source's integer coordinate grid: `world = raw × scale + offset` (LAS headers).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quantum {
    /// Size of one step on each axis, in world units.
    pub scale: DVec3,
    /// World coordinate of raw value 0 on each axis.
    pub offset: DVec3,
}

/// Where a cloud's f32 positions sit in the world, for scanner coordinates too large for f32.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Georef {
    /// World coordinate of the local origin: `world = origin + position`, in f64.
    pub origin: DVec3,
    /// The source's coordinate grid, kept so that outputs land back on it.
    pub quantum: Option<Quantum>,
}

impl Georef {
    /// An origin near the centre of `lo..hi` (world units), rounded to whole units so that
    /// it stays readable; f32 positions then keep precision relative to the extent.
    pub fn centred(lo: DVec3, hi: DVec3, quantum: Option<Quantum>) -> Self {
        Self {
            origin: ((lo + hi) * 0.5).round(),
            quantum,
        }
    }

    /// The world coordinate of local position `p`, snapped onto the source's grid if any.
    pub fn world(&self, p: Vec3) -> DVec3 {
        let w = self.origin + p.as_dvec3();
        match self.quantum {
            Some(q) => ((w - q.offset) / q.scale).round() * q.scale + q.offset,
            None => w,
        }
    }

    /// The local f32 position of world coordinate `w`.
    pub fn local(&self, w: DVec3) -> Vec3 {
        (w - self.origin).as_vec3()
    }
}

/// A point cloud: positions, optional unit normals and named attribute columns.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    /// Point positions in input units, relative to `georef`'s origin when there is one.
    pub positions: Vec<Vec3>,
    /// Unit normals, one per point, when known.
    pub normals: Option<Vec<Vec3>>,
    /// Extra per-point columns in insertion order.
    pub attributes: Vec<Attribute>,
    /// World placement of large scanner coordinates; `None` when positions are the world.
    pub georef: Option<Georef>,
}

impl PointCloud {
    /// A cloud from positions only.
    pub fn from_positions(positions: Vec<Vec3>) -> Self {
        Self {
            positions,
            normals: None,
            attributes: Vec::new(),
            georef: None,
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// True when the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// The column called `name`, if present.
    pub fn attribute(&self, name: &str) -> Option<&AttrData> {
        self.attributes
            .iter()
            .find(|a| a.name == name)
            .map(|a| &a.data)
    }

    /// The f32 column called `name`, if present and of that type.
    pub fn attribute_f32(&self, name: &str) -> Option<&[f32]> {
        match self.attribute(name) {
            Some(AttrData::F32(v)) => Some(v),
            _ => None,
        }
    }

    /// Adds or replaces a column; its length must equal the number of points.
    pub fn set_attribute(&mut self, name: &str, data: AttrData) -> Result<(), CloudError> {
        if data.len() != self.len() {
            return Err(CloudError::LengthMismatch {
                name: name.to_string(),
                expected: self.len(),
                got: data.len(),
            });
        }
        if let Some(a) = self.attributes.iter_mut().find(|a| a.name == name) {
            a.data = data;
        } else {
            self.attributes.push(Attribute {
                name: name.to_string(),
                data,
            });
        }
        Ok(())
    }

    /// Appends points (with normals when the cloud has them); other columns get zeros.
    pub fn append(&mut self, positions: &[Vec3], normals: &[Vec3]) {
        self.positions.extend_from_slice(positions);
        if let Some(n) = &mut self.normals {
            n.extend_from_slice(normals);
            n.resize(self.positions.len(), Vec3::Z);
        }
        let len = self.positions.len();
        for a in &mut self.attributes {
            match &mut a.data {
                AttrData::F32(v) => v.resize(len, 0.0),
                AttrData::U32(v) => v.resize(len, 0),
            }
        }
    }

    /// A cloud with no points and this one's columns, normals (if any) and georef: the
    /// template of a chunk written after this cloud.
    pub fn empty_like(&self) -> PointCloud {
        PointCloud {
            positions: Vec::new(),
            normals: self.normals.as_ref().map(|_| Vec::new()),
            attributes: self
                .attributes
                .iter()
                .map(|a| Attribute {
                    name: a.name.clone(),
                    data: match a.data {
                        AttrData::F32(_) => AttrData::F32(Vec::new()),
                        AttrData::U32(_) => AttrData::U32(Vec::new()),
                    },
                })
                .collect(),
            georef: self.georef,
        }
    }

    /// The world coordinate of point `i` in f64 (its position plus the origin, if any).
    pub fn world(&self, i: usize) -> DVec3 {
        match &self.georef {
            Some(g) => g.world(self.positions[i]),
            None => self.positions[i].as_dvec3(),
        }
    }

    /// Joins the chunks `next` yields one after another (all with the same columns) into one
    /// cloud; `Ok(None)` when it yields none.
    pub fn gather(
        mut next: impl FnMut() -> Result<Option<PointCloud>, String>,
    ) -> Result<Option<PointCloud>, String> {
        let mut cloud: Option<PointCloud> = None;
        while let Some(chunk) = next()? {
            match &mut cloud {
                None => cloud = Some(chunk),
                Some(c) => c.concat(chunk).map_err(|e| e.to_string())?,
            }
        }
        Ok(cloud)
    }

    /// Appends every point of `other`, which must have the same normals and columns.
    pub fn concat(&mut self, other: PointCloud) -> Result<(), CloudError> {
        let same_columns = self.attributes.len() == other.attributes.len()
            && self.normals.is_some() == other.normals.is_some()
            && self.attributes.iter().zip(&other.attributes).all(|(a, b)| {
                a.name == b.name
                    && std::mem::discriminant(&a.data) == std::mem::discriminant(&b.data)
            });
        if !same_columns {
            return Err(CloudError::LengthMismatch {
                name: "columns of an appended chunk".into(),
                expected: self.attributes.len(),
                got: other.attributes.len(),
            });
        }
        self.positions.extend(other.positions);
        if let (Some(a), Some(b)) = (&mut self.normals, other.normals) {
            a.extend(b);
        }
        for (a, b) in self.attributes.iter_mut().zip(other.attributes) {
            match (&mut a.data, b.data) {
                (AttrData::F32(x), AttrData::F32(y)) => x.extend(y),
                (AttrData::U32(x), AttrData::U32(y)) => x.extend(y),
                _ => {}
            }
        }
        Ok(())
    }

    /// Axis-aligned bounding box `(min, max)`; `None` when empty.
    pub fn bbox(&self) -> Option<(Vec3, Vec3)> {
        bbox(&self.positions)
    }

    /// Checks column lengths and coordinates, renormalises normals, and applies `policy` to
    /// non-finite points. Returns the number of points dropped.
    pub fn validate(&mut self, policy: NonFinitePolicy) -> Result<usize, CloudError> {
        let n = self.len();
        if let Some(nrm) = &self.normals {
            if nrm.len() != n {
                return Err(CloudError::LengthMismatch {
                    name: "normals".into(),
                    expected: n,
                    got: nrm.len(),
                });
            }
        }
        for a in &self.attributes {
            if a.data.len() != n {
                return Err(CloudError::LengthMismatch {
                    name: a.name.clone(),
                    expected: n,
                    got: a.data.len(),
                });
            }
        }
        let keep: Vec<bool> = self.positions.iter().map(|p| p.is_finite()).collect();
        let bad = keep.iter().filter(|k| !**k).count();
        if bad > 0 {
            match policy {
                NonFinitePolicy::Error => {
                    let index = keep.iter().position(|k| !*k).unwrap_or(0);
                    return Err(CloudError::NonFinite { index });
                }
                NonFinitePolicy::Drop => {
                    retain_mask(&mut self.positions, &keep);
                    if let Some(nrm) = &mut self.normals {
                        retain_mask(nrm, &keep);
                    }
                    for a in &mut self.attributes {
                        a.data.retain(&keep);
                    }
                }
            }
        }
        if let Some(nrm) = &mut self.normals {
            for v in nrm.iter_mut() {
                // A unit normal is kept bit for bit, so that validating a cloud twice (a job's
                // stored input, read again) changes nothing; a zero or broken one carries no
                // orientation and becomes zero.
                let unit = (v.length_squared() - 1.0).abs() <= 4.0 * f32::EPSILON;
                if !unit {
                    *v = v.try_normalize().unwrap_or(Vec3::ZERO);
                }
            }
        }
        Ok(bad)
    }
}

/// Axis-aligned bounding box of `points`; `None` when empty.
pub fn bbox(points: &[Vec3]) -> Option<(Vec3, Vec3)> {
    let first = *points.first()?;
    Some(
        points
            .iter()
            .fold((first, first), |(lo, hi), p| (lo.min(*p), hi.max(*p))),
    )
}

fn retain_mask<T>(v: &mut Vec<T>, keep: &[bool]) {
    let mut i = 0;
    v.retain(|_| {
        let k = keep[i];
        i += 1;
        k
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drop_policy_removes_non_finite_rows_from_every_column() {
        let mut c =
            PointCloud::from_positions(vec![Vec3::ZERO, Vec3::new(f32::NAN, 0.0, 0.0), Vec3::ONE]);
        c.normals = Some(vec![Vec3::Z * 2.0, Vec3::Z, Vec3::X * 3.0]);
        c.set_attribute("s", AttrData::F32(vec![0.1, 0.2, 0.3]))
            .unwrap();
        assert_eq!(
            c.clone().validate(NonFinitePolicy::Error),
            Err(CloudError::NonFinite { index: 1 })
        );
        assert_eq!(c.validate(NonFinitePolicy::Drop), Ok(1));
        assert_eq!(c.len(), 2);
        assert_eq!(c.attribute_f32("s"), Some(&[0.1, 0.3][..]));
        assert_eq!(c.normals.as_ref().unwrap()[1], Vec3::X);
        assert_eq!(c.normals.as_ref().unwrap()[0], Vec3::Z);
    }

    #[test]
    fn validation_normalises_normals_once_and_keeps_unit_ones_bit_for_bit() {
        // Unit normals from a normalisation, whose length may be a few ulps off 1.
        let mut unit: Vec<Vec3> = (0..1_000)
            .map(|k| {
                let t = k as f32 * 0.37;
                Vec3::new(t.sin(), t.cos() * 0.3, (t * 1.7).cos() + 0.1).normalize()
            })
            .collect();
        unit.extend([
            Vec3::new(3.0, 4.0, 0.0),
            Vec3::ZERO,
            Vec3::new(f32::NAN, 0.0, 1.0),
        ]);
        let n = unit.len();
        let mut c = PointCloud::from_positions(vec![Vec3::ZERO; n]);
        c.normals = Some(unit.clone());
        c.validate(NonFinitePolicy::Error).unwrap();
        let once = c.normals.clone().unwrap();
        assert_eq!(once[..n - 3], unit[..n - 3], "unit normals changed");
        assert_eq!(once[n - 3], Vec3::new(0.6, 0.8, 0.0));
        assert_eq!((once[n - 2], once[n - 1]), (Vec3::ZERO, Vec3::ZERO));
        c.validate(NonFinitePolicy::Error).unwrap();
        assert_eq!(
            c.normals.unwrap(),
            once,
            "a second validation changed the normals"
        );
    }

    #[test]
    fn attribute_length_is_checked() {
        let mut c = PointCloud::from_positions(vec![Vec3::ZERO; 3]);
        assert!(c.set_attribute("patch", AttrData::U32(vec![1, 2])).is_err());
    }

    #[test]
    fn a_georef_keeps_utm_coordinates_on_their_grid_through_f32_offsets() {
        let q = Quantum {
            scale: DVec3::splat(0.001),
            offset: DVec3::new(500_000.0, 4_000_000.0, 0.0),
        };
        let g = Georef::centred(
            DVec3::new(500_000.0, 4_000_000.0, 10.0),
            DVec3::new(501_000.0, 4_001_000.0, 90.0),
            Some(q),
        );
        assert_eq!(g.origin, DVec3::new(500_500.0, 4_000_500.0, 50.0));
        // Every millimetre step within ±500 m comes back exactly after the f32 offset.
        for k in [0i64, 1, 499_999, -499_999, 123_457] {
            let w = q.offset
                + DVec3::new(500_000.0, 500_000.0, 50_000.0) * 0.001
                + DVec3::splat(k as f64 * 0.001);
            let w = ((w - q.offset) / q.scale).round() * q.scale + q.offset;
            assert_eq!(g.world(g.local(w)), w, "step {k}");
        }
        // Without a grid, the f32 offset holds the coordinate to f32 precision of the extent.
        let free = Georef {
            origin: g.origin,
            quantum: None,
        };
        let w = DVec3::new(500_123.456_789, 4_000_987.654_321, 12.5);
        assert!((free.world(free.local(w)) - w).abs().max_element() < 1e-4);
    }
}
