//! Property tests: write -> read is exact for all three encodings, organized or not, NaN
//! included; and no input, however mangled, panics the reader.

use maploc_formats::pcd::{read_pcd, read_pcd_from, write_pcd, write_pcd_to, Encoding, PcdReader};
use maploc_geom::{Point, PointCloud};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;

/// Any f32 bit pattern for binary (NaN payloads included); ascii can only carry finite values,
/// infinities and the canonical NaN, which is what PCL writes and reads.
fn coord(ascii: bool) -> BoxedStrategy<f32> {
    if ascii {
        prop_oneof![
            4 => -1e4f32..1e4,
            1 => Just(f32::NAN),
            1 => Just(f32::INFINITY),
            1 => Just(-0.0f32),
            1 => any::<f32>().prop_filter("finite", |v| v.is_finite()),
        ]
        .boxed()
    } else {
        prop_oneof![
            3 => any::<u32>().prop_map(f32::from_bits),
            1 => Just(f32::NAN),
        ]
        .boxed()
    }
}

fn cloud(ascii: bool) -> impl Strategy<Value = PointCloud> {
    let shape = prop_oneof![(0u32..50).prop_map(|w| (w, 1)), (1u32..12, 2u32..8)];
    (shape, -10f32..10.0, prop::array::uniform3(-1f32..1.0)).prop_flat_map(
        move |((w, h), t, axis)| {
            let n = (w * h) as usize;
            prop::collection::vec(prop::array::uniform3(coord(ascii)), n).prop_map(move |pts| {
                let mut c = PointCloud::organized(
                    w,
                    h,
                    pts.into_iter()
                        .map(|[x, y, z]| Point::new(x, y, z))
                        .collect(),
                )
                .expect("sized");
                let rot = UnitQuaternion::from_scaled_axis(Vector3::from(axis));
                c.viewpoint = Isometry3::from_parts(Translation3::new(t, -t, 0.5), rot);
                c
            })
        },
    )
}

fn same_bits(a: &PointCloud, b: &PointCloud) -> Result<(), TestCaseError> {
    prop_assert_eq!((a.width, a.height, a.len()), (b.width, b.height, b.len()));
    for (i, (p, q)) in a.points.iter().zip(&b.points).enumerate() {
        for k in 0..3 {
            prop_assert_eq!(p[k].to_bits(), q[k].to_bits(), "point {} axis {}", i, k);
        }
    }
    let (va, vb) = (&a.viewpoint, &b.viewpoint);
    prop_assert_eq!(va.translation, vb.translation);
    prop_assert_eq!(va.rotation.coords, vb.rotation.coords);
    Ok(())
}

fn roundtrip(c: &PointCloud, encoding: Encoding) -> Result<(), TestCaseError> {
    let mut bytes = Vec::new();
    write_pcd_to(&mut bytes, "mem", c, encoding).unwrap();
    let back = read_pcd_from(&bytes[..], "mem").map_err(|e| TestCaseError::fail(e.to_string()))?;
    same_bits(c, &back)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    #[test]
    fn ascii_roundtrip_is_exact(c in cloud(true)) {
        roundtrip(&c, Encoding::Ascii)?;
    }

    #[test]
    fn binary_roundtrip_is_exact(c in cloud(false)) {
        roundtrip(&c, Encoding::Binary)?;
    }

    #[test]
    fn binary_compressed_roundtrip_is_exact(c in cloud(false)) {
        roundtrip(&c, Encoding::BinaryCompressed)?;
    }

    /// Arbitrary bytes, alone or after a valid header, never panic.
    #[test]
    fn arbitrary_bytes_never_panic(
        junk in prop::collection::vec(any::<u8>(), 0..400),
        header in prop::sample::select(vec![
            "",
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA ascii\n",
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA binary\n",
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA binary_compressed\n",
            "FIELDS x y z\nPOINTS 4000000000\nDATA binary_compressed\n",
        ]),
    ) {
        let mut bytes = header.as_bytes().to_vec();
        bytes.extend_from_slice(&junk);
        let mut c = PointCloud::new();
        if PcdReader::new().parse_into(&bytes, "junk", &mut c).is_err() {
            prop_assert!(c.is_empty());
        }
    }

    /// Valid files with bytes flipped or cut off never panic, and a failure leaves no points.
    #[test]
    fn mangled_files_never_panic(
        c in cloud(false),
        enc in prop::sample::select(vec![Encoding::Ascii, Encoding::Binary, Encoding::BinaryCompressed]),
        flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..6),
        cut in any::<prop::sample::Index>(),
        do_cut in any::<bool>(),
    ) {
        let mut bytes = Vec::new();
        write_pcd_to(&mut bytes, "mem", &c, enc).unwrap();
        for (at, v) in flips {
            let i = at.index(bytes.len());
            bytes[i] = v;
        }
        if do_cut {
            bytes.truncate(cut.index(bytes.len() + 1));
        }
        let mut out = PointCloud::new();
        match PcdReader::new().parse_into(&bytes, "mangled", &mut out) {
            Ok(()) => prop_assert_eq!(out.len() as u64, out.width as u64 * out.height as u64),
            Err(_) => prop_assert!(out.is_empty()),
        }
    }
}

#[test]
fn file_roundtrip_through_the_filesystem() {
    let dir = tempfile::tempdir().unwrap();
    let pts: Vec<Point> = (0..640 * 480)
        .map(|i| {
            if i % 7 == 0 {
                Point::new(f32::NAN, f32::NAN, f32::NAN)
            } else {
                Point::new(i as f32 * 1e-3, -1.0, 2.5)
            }
        })
        .collect();
    let c = PointCloud::organized(640, 480, pts).unwrap();
    for enc in [
        Encoding::Ascii,
        Encoding::Binary,
        Encoding::BinaryCompressed,
    ] {
        let path = dir.path().join(format!("{enc}.pcd"));
        write_pcd(&path, &c, enc).unwrap();
        let back = read_pcd(&path).unwrap();
        same_bits(&c, &back).unwrap();
    }
    // The organized NaN-heavy layout compresses well field by field.
    let size = |e: &str| {
        std::fs::metadata(dir.path().join(format!("{e}.pcd")))
            .unwrap()
            .len()
    };
    assert!(
        size("binary_compressed") < size("binary") / 2,
        "{} vs {}",
        size("binary_compressed"),
        size("binary")
    );
    // No temporary file is left behind.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 3);
}

#[test]
fn empty_cloud_roundtrips() {
    for enc in [
        Encoding::Ascii,
        Encoding::Binary,
        Encoding::BinaryCompressed,
    ] {
        let mut bytes = Vec::new();
        write_pcd_to(&mut bytes, "mem", &PointCloud::new(), enc).unwrap();
        let back = read_pcd_from(&bytes[..], "mem").unwrap();
        assert_eq!((back.len(), back.width, back.height), (0, 0, 1));
    }
}
