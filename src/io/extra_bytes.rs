//! LAS 1.4 "extra bytes" descriptors (VLR `LASF_Spec`/4): named per-point values stored after
//! the standard fields of each record, how crease keeps normals and its own columns in LAS.

/// The VLR user id of extra-bytes descriptors.
pub const USER_ID: &str = "LASF_Spec";
/// The VLR record id of extra-bytes descriptors.
pub const RECORD_ID: u16 = 4;
/// Bytes per descriptor.
pub const DESCRIPTOR_LEN: usize = 192;

/// The value type of one extra-bytes field (LAS 1.4 R15, Table 24).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExtraType {
    /// `undocumented`: that many opaque bytes.
    Opaque(u8),
    /// unsigned char.
    U8,
    /// char.
    I8,
    /// unsigned short.
    U16,
    /// short.
    I16,
    /// unsigned long.
    U32,
    /// long.
    I32,
    /// unsigned long long.
    U64,
    /// long long.
    I64,
    /// float.
    F32,
    /// double.
    F64,
}

impl ExtraType {
    fn from_code(code: u8, options: u8) -> Result<Self, String> {
        Ok(match code {
            0 => ExtraType::Opaque(options),
            1 => ExtraType::U8,
            2 => ExtraType::I8,
            3 => ExtraType::U16,
            4 => ExtraType::I16,
            5 => ExtraType::U32,
            6 => ExtraType::I32,
            7 => ExtraType::U64,
            8 => ExtraType::I64,
            9 => ExtraType::F32,
            10 => ExtraType::F64,
            _ => {
                return Err(format!(
                "extra-bytes data type {code} is not supported (arrays of 2 or 3 values, types \
                 11-30, are deprecated in LAS 1.4); rewrite the file with one field per value"
            ))
            }
        })
    }

    fn code(self) -> u8 {
        match self {
            ExtraType::Opaque(_) => 0,
            ExtraType::U8 => 1,
            ExtraType::I8 => 2,
            ExtraType::U16 => 3,
            ExtraType::I16 => 4,
            ExtraType::U32 => 5,
            ExtraType::I32 => 6,
            ExtraType::U64 => 7,
            ExtraType::I64 => 8,
            ExtraType::F32 => 9,
            ExtraType::F64 => 10,
        }
    }

    /// Bytes one value takes in a record.
    pub fn size(self) -> usize {
        match self {
            ExtraType::Opaque(n) => n as usize,
            ExtraType::U8 | ExtraType::I8 => 1,
            ExtraType::U16 | ExtraType::I16 => 2,
            ExtraType::U32 | ExtraType::I32 | ExtraType::F32 => 4,
            ExtraType::U64 | ExtraType::I64 | ExtraType::F64 => 8,
        }
    }

    /// True for the integer types (kept as integer columns).
    pub fn is_integer(self) -> bool {
        !matches!(self, ExtraType::F32 | ExtraType::F64 | ExtraType::Opaque(_))
    }
}

/// One named field in the extra bytes of each point record.
#[derive(Debug, Clone, PartialEq)]
pub struct ExtraField {
    /// Field name (at most 32 bytes).
    pub name: String,
    /// Value type.
    pub ty: ExtraType,
    /// Byte offset inside the record's extra bytes.
    pub offset: usize,
    /// `value = raw × scale + offset`, when the descriptor sets them.
    pub scale: Option<f64>,
    /// See `scale`.
    pub add: Option<f64>,
}

impl ExtraField {
    /// The value of this field in `extra` (one record's extra bytes), as f64.
    pub fn value(&self, extra: &[u8]) -> Option<f64> {
        let b = extra.get(self.offset..self.offset + self.ty.size())?;
        macro_rules! le {
            ($t:ty) => {
                <$t>::from_le_bytes(b.try_into().ok()?) as f64
            };
        }
        let raw = match self.ty {
            ExtraType::Opaque(_) => return None,
            ExtraType::U8 => b[0] as f64,
            ExtraType::I8 => b[0] as i8 as f64,
            ExtraType::U16 => le!(u16),
            ExtraType::I16 => le!(i16),
            ExtraType::U32 => le!(u32),
            ExtraType::I32 => le!(i32),
            ExtraType::U64 => le!(u64),
            ExtraType::I64 => le!(i64),
            ExtraType::F32 => le!(f32),
            ExtraType::F64 => le!(f64),
        };
        Some(raw * self.scale.unwrap_or(1.0) + self.add.unwrap_or(0.0))
    }
}

/// Parses the descriptors of an extra-bytes VLR; `record_extra` is the point format's count
/// of extra bytes, which the fields must fit in.
pub fn parse(data: &[u8], record_extra: usize) -> Result<Vec<ExtraField>, String> {
    if !data.len().is_multiple_of(DESCRIPTOR_LEN) {
        return Err(format!(
            "the extra-bytes VLR is {} bytes, not a multiple of {DESCRIPTOR_LEN}",
            data.len()
        ));
    }
    let mut fields = Vec::new();
    let mut offset = 0;
    for d in data.chunks_exact(DESCRIPTOR_LEN) {
        let ty = ExtraType::from_code(d[2], d[3])?;
        let options = d[3];
        let name_bytes = &d[4..36];
        let end = name_bytes.iter().position(|b| *b == 0).unwrap_or(32);
        let name = String::from_utf8_lossy(&name_bytes[..end])
            .trim()
            .to_string();
        let f64_at = |at: usize| f64::from_le_bytes(d[at..at + 8].try_into().unwrap_or([0; 8]));
        let field = ExtraField {
            name,
            ty,
            offset,
            scale: (ty != ExtraType::Opaque(options) && options & 0b1000 != 0).then(|| f64_at(112)),
            add: (ty != ExtraType::Opaque(options) && options & 0b1_0000 != 0).then(|| f64_at(136)),
        };
        offset += ty.size();
        fields.push(field);
    }
    if offset > record_extra {
        return Err(format!(
            "the extra-bytes descriptors need {offset} bytes per point but records carry \
             {record_extra}; the file's header or VLR is damaged"
        ));
    }
    Ok(fields)
}

/// The VLR data describing `fields` (name, type) laid out in order.
pub fn encode(fields: &[(&str, ExtraType)]) -> Vec<u8> {
    let mut out = Vec::with_capacity(fields.len() * DESCRIPTOR_LEN);
    for (name, ty) in fields {
        let mut d = [0u8; DESCRIPTOR_LEN];
        d[2] = ty.code();
        if let ExtraType::Opaque(n) = ty {
            d[3] = *n;
        }
        let n = name.len().min(32);
        d[4..4 + n].copy_from_slice(&name.as_bytes()[..n]);
        let desc = b"written by crease";
        d[160..160 + desc.len()].copy_from_slice(desc);
        out.extend_from_slice(&d);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn descriptors_round_trip_and_values_decode_at_their_offsets() {
        let vlr = encode(&[("sharpness", ExtraType::F32), ("patch", ExtraType::U32)]);
        let f = parse(&vlr, 8).unwrap();
        assert_eq!(f[0].name, "sharpness");
        assert_eq!((f[0].offset, f[1].offset), (0, 4));
        let mut rec = 0.25f32.to_le_bytes().to_vec();
        rec.extend_from_slice(&7u32.to_le_bytes());
        assert_eq!(f[0].value(&rec), Some(0.25));
        assert_eq!(f[1].value(&rec), Some(7.0));
        assert!(parse(&vlr, 4).unwrap_err().contains("damaged"));
        assert!(parse(&vlr[..100], 8).is_err());
    }
}
