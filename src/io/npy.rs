//! Minimal writer of NumPy `.npy` files (format 1.0, little-endian f32, C order).

use std::io::Write;

/// The bytes of an `.npy` file holding `data` with `shape`.
pub fn f32_bytes(shape: &[usize], data: &[f32]) -> Vec<u8> {
    debug_assert_eq!(shape.iter().product::<usize>(), data.len());
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let tuple = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {tuple}, }}");
    // Magic (6) + version (2) + length (2) + header + '\n' is padded to a multiple of 64.
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len() * 4);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        let _ = out.write_all(&v.to_le_bytes());
    }
    out
}

/// Reads a little-endian f32 `.npy` file (C order): its shape and values.
pub fn read_f32(bytes: &[u8]) -> Result<(Vec<usize>, Vec<f32>), String> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err("not an .npy file (bad magic)".into());
    }
    let (hlen, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(format!("unsupported .npy version {v}")),
    };
    let header = bytes
        .get(start..start + hlen)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or("truncated .npy header")?;
    if !header.contains("'descr': '<f4'") || header.contains("'fortran_order': True") {
        return Err(format!(
            "expected little-endian float32 in C order, header is {header}"
        ));
    }
    let shape_txt = header
        .split("'shape': (")
        .nth(1)
        .and_then(|t| t.split(')').next())
        .ok_or("no shape in .npy header")?;
    let shape: Vec<usize> = shape_txt
        .split(',')
        .map(str::trim)
        .filter(|t| !t.is_empty())
        .map(|t| t.parse().map_err(|_| format!("bad dimension '{t}'")))
        .collect::<Result<_, _>>()?;
    let n: usize = shape.iter().product();
    let data = &bytes[start + hlen..];
    if data.len() != n * 4 {
        return Err(format!(
            "shape {shape:?} needs {} bytes of data, found {}",
            n * 4,
            data.len()
        ));
    }
    Ok((
        shape,
        data.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
    ))
}

#[cfg(test)]
mod tests {
    #[test]
    fn round_trips_through_the_reader() {
        let b = super::f32_bytes(&[2, 1, 2], &[1.0, -2.0, 3.5, 4.0]);
        assert_eq!(
            super::read_f32(&b).unwrap(),
            (vec![2, 1, 2], vec![1.0, -2.0, 3.5, 4.0])
        );
        assert!(super::read_f32(&b[..b.len() - 1]).is_err());
        assert!(super::read_f32(b"garbage").is_err());
    }

    #[test]
    fn header_is_aligned_and_describes_the_array() {
        let b = super::f32_bytes(&[2, 3], &[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
        let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
        assert_eq!((10 + hlen) % 64, 0);
        let h = std::str::from_utf8(&b[10..10 + hlen]).unwrap();
        assert!(h.contains("'shape': (2, 3)") && h.ends_with('\n'));
        assert_eq!(b.len(), 10 + hlen + 24);
        assert_eq!(&b[10 + hlen + 4..10 + hlen + 8], &1f32.to_le_bytes());
        let v = super::f32_bytes(&[3], &[1.0, 2.0, 3.0]);
        let vlen = u16::from_le_bytes([v[8], v[9]]) as usize;
        assert!(std::str::from_utf8(&v[10..10 + vlen])
            .unwrap()
            .contains("(3,)"));
    }
}
