//! Field layouts other writers produce: extra fields before, between and after x y z, COUNT > 1,
//! `_` padding, F8 coordinates, old headers. Files are built here by a small independent encoder
//! (with a literal-only LZF writer), so the reader is not only tested against its own writer.

use maploc_formats::pcd::{read_pcd_from, Encoding};
use maploc_geom::Point;

/// (name, SIZE, TYPE, COUNT)
type FieldSpec = (&'static str, usize, char, usize);

/// Encodes one value of a field element.
fn encode(v: f64, size: usize, ty: char, out: &mut Vec<u8>) {
    match (ty, size) {
        ('F', 4) => out.extend_from_slice(&(v as f32).to_le_bytes()),
        ('F', 8) => out.extend_from_slice(&v.to_le_bytes()),
        ('I', 1) => out.extend_from_slice(&(v as i8).to_le_bytes()),
        ('I', 2) => out.extend_from_slice(&(v as i16).to_le_bytes()),
        ('I', 4) => out.extend_from_slice(&(v as i32).to_le_bytes()),
        ('I', 8) => out.extend_from_slice(&(v as i64).to_le_bytes()),
        ('U', 1) => out.extend_from_slice(&(v as u8).to_le_bytes()),
        ('U', 2) => out.extend_from_slice(&(v as u16).to_le_bytes()),
        ('U', 4) => out.extend_from_slice(&(v as u32).to_le_bytes()),
        ('U', 8) => out.extend_from_slice(&(v as u64).to_le_bytes()),
        _ => unreachable!("test spec"),
    }
}

/// The value of element `e` of field `f` of point `i`: x y z get recognisable coordinates.
fn value(spec: &[FieldSpec], f: usize, e: usize, i: usize) -> f64 {
    match spec[f].0 {
        "x" => i as f64 * 0.5,
        "y" => -(i as f64) - 0.25,
        "z" => 100.0 + i as f64,
        _ => ((f * 7 + e * 3 + i) % 100) as f64,
    }
}

/// Literal-only LZF: valid liblzf input, written without the crate's compressor.
fn lzf_literals(data: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    for chunk in data.chunks(32) {
        out.push((chunk.len() - 1) as u8);
        out.extend_from_slice(chunk);
    }
    out
}

fn build(spec: &[FieldSpec], n: usize, encoding: Encoding, header_extra: &str) -> Vec<u8> {
    let list = |f: &dyn Fn(&FieldSpec) -> String| spec.iter().map(f).collect::<Vec<_>>().join(" ");
    let mut file = format!(
        "# written by a test\nVERSION 0.7\nFIELDS {}\nSIZE {}\nTYPE {}\nCOUNT {}\n{header_extra}WIDTH {n}\nHEIGHT 1\nVIEWPOINT 1 2 3 1 0 0 0\nPOINTS {n}\nDATA {}\n",
        list(&|s| s.0.to_string()),
        list(&|s| s.1.to_string()),
        list(&|s| s.2.to_string()),
        list(&|s| s.3.to_string()),
        encoding.keyword()
    )
    .into_bytes();
    match encoding {
        Encoding::Ascii => {
            for i in 0..n {
                let mut vals = Vec::new();
                for (f, s) in spec.iter().enumerate() {
                    for e in 0..s.3 {
                        vals.push(value(spec, f, e, i).to_string());
                    }
                }
                file.extend_from_slice(vals.join(" ").as_bytes());
                file.push(b'\n');
            }
        }
        Encoding::Binary => {
            for i in 0..n {
                for (f, s) in spec.iter().enumerate() {
                    for e in 0..s.3 {
                        encode(value(spec, f, e, i), s.1, s.2, &mut file);
                    }
                }
            }
        }
        Encoding::BinaryCompressed => {
            let mut soa = Vec::new();
            for (f, s) in spec.iter().enumerate() {
                for i in 0..n {
                    for e in 0..s.3 {
                        encode(value(spec, f, e, i), s.1, s.2, &mut soa);
                    }
                }
            }
            let block = lzf_literals(&soa);
            file.extend_from_slice(&(block.len() as u32).to_le_bytes());
            file.extend_from_slice(&(soa.len() as u32).to_le_bytes());
            file.extend_from_slice(&block);
        }
    }
    file
}

const ENCODINGS: [Encoding; 3] = [
    Encoding::Ascii,
    Encoding::Binary,
    Encoding::BinaryCompressed,
];

fn check(spec: &[FieldSpec], n: usize) {
    for enc in ENCODINGS {
        let bytes = build(spec, n, enc, "");
        let c = read_pcd_from(&bytes[..], "test.pcd").unwrap_or_else(|e| panic!("{enc}: {e}"));
        assert_eq!(c.len(), n, "{enc}");
        for (i, p) in c.points.iter().enumerate() {
            let want = Point::new(i as f32 * 0.5, -(i as f32) - 0.25, 100.0 + i as f32);
            assert_eq!(*p, want, "{enc} point {i}");
        }
        assert_eq!(
            c.viewpoint.translation.vector,
            nalgebra::Vector3::new(1.0, 2.0, 3.0)
        );
    }
}

#[test]
fn xyz_rgb_normals_curvature() {
    check(
        &[
            ("x", 4, 'F', 1),
            ("y", 4, 'F', 1),
            ("z", 4, 'F', 1),
            ("rgb", 4, 'U', 1),
            ("normal_x", 4, 'F', 1),
            ("normal_y", 4, 'F', 1),
            ("normal_z", 4, 'F', 1),
            ("curvature", 4, 'F', 1),
        ],
        37,
    );
}

#[test]
fn fields_before_between_and_after_xyz_with_counts_and_padding() {
    check(
        &[
            ("intensity", 2, 'U', 1),
            ("x", 4, 'F', 1),
            ("_", 1, 'U', 3),
            ("y", 4, 'F', 1),
            ("histogram", 4, 'F', 33),
            ("ring", 1, 'I', 1),
            ("z", 4, 'F', 1),
            ("t", 8, 'U', 1),
            ("offset", 8, 'I', 2),
        ],
        41,
    );
}

#[test]
fn xyz_as_float64_in_any_order() {
    check(
        &[
            ("z", 8, 'F', 1),
            ("label", 4, 'I', 1),
            ("x", 8, 'F', 1),
            ("y", 4, 'F', 1),
        ],
        29,
    );
}

#[test]
fn old_headers_without_width_height_viewpoint_count_and_crlf() {
    let text = "# .PCD v.5 - Point Cloud Data file format\r\nVERSION .5\r\n\r\nCOLUMNS x y z\r\nSIZE 4 4 4\r\nTYPE F F F\r\nPOINTS 2\r\nDATA ascii\r\n1 2 3\r\n\r\n4 5 nan\r\n";
    let c = read_pcd_from(text.as_bytes(), "old.pcd").unwrap();
    assert_eq!((c.width, c.height, c.len()), (2, 1, 2));
    assert_eq!(c.points[0], Point::new(1.0, 2.0, 3.0));
    assert!(c.points[1].z.is_nan() && c.points[1].x == 4.0);
    // .6: SIZE/TYPE omitted altogether default to F 4.
    let text = "VERSION .6\nFIELDS x y z\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n-1 -2 -3\n";
    let c = read_pcd_from(text.as_bytes(), "v6.pcd").unwrap();
    assert_eq!(c.points, vec![Point::new(-1.0, -2.0, -3.0)]);
}

#[test]
fn organized_header_and_viewpoint() {
    let text = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 2\nVIEWPOINT 0.5 0 -1 0 0 0 1\nPOINTS 4\nDATA ascii\n1 1 1\nnan nan nan\n2 2 2\n3 3 3\n";
    let c = read_pcd_from(text.as_bytes(), "org.pcd").unwrap();
    assert!(c.is_organized());
    assert_eq!((c.width, c.height), (2, 2));
    assert_eq!(c.at(0, 1).x, 2.0);
    assert_eq!(c.count_finite(), 3);
    // qw qx qy qz = 0 0 0 1: a half turn about z.
    let p = c.viewpoint * nalgebra::Point3::new(1.0f32, 0.0, 0.0);
    assert!(
        (p - nalgebra::Point3::new(-0.5, 0.0, -1.0)).norm() < 1e-6,
        "{p}"
    );
}

#[test]
fn unknown_keywords_are_ignored_as_pcl_does() {
    let text = "VERSION 0.7\nFIELDS x y z\nFROBNICATE 3\nWIDTH 1\nPOINTS 1\nDATA ascii\n1 2 3\n";
    let c = read_pcd_from(text.as_bytes(), "k.pcd").unwrap();
    assert_eq!(c.len(), 1);
}
