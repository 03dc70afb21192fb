//! Every class of malformed PCD input is an error naming the file, the place and the problem;
//! and the destination cloud is never left partly filled.

use maploc_formats::pcd::{
    read_pcd, read_pcd_from, write_pcd_to, Encoding, Location, PcdErrorKind, PcdReader,
};
use maploc_geom::{Point, PointCloud};

const HEAD: &str = "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\n";

fn err(bytes: &[u8]) -> String {
    let e = read_pcd_from(bytes, "bad.pcd").expect_err("must fail");
    let msg = e.to_string();
    assert!(msg.starts_with("bad.pcd: "), "{msg}");
    msg
}

fn contains(msg: &str, parts: &[&str]) {
    for p in parts {
        assert!(msg.contains(p), "{msg:?} lacks {p:?}");
    }
}

fn two_points(encoding: Encoding) -> Vec<u8> {
    let c = PointCloud::from_points(vec![Point::new(1.0, 2.0, 3.0), Point::new(4.0, 5.0, 6.0)]);
    let mut out = Vec::new();
    write_pcd_to(&mut out, "x", &c, encoding).unwrap();
    out
}

#[test]
fn missing_file_names_it() {
    let e = read_pcd("/nonexistent/dir/map.pcd").unwrap_err();
    contains(&e.to_string(), &["/nonexistent/dir/map.pcd", "cannot open"]);
}

#[test]
fn unknown_field_type_and_size() {
    let t = HEAD.replace("TYPE F F F", "TYPE F F X") + "DATA ascii\n1 2 3\n4 5 6\n";
    contains(&err(t.as_bytes()), &["header line 5", "TYPE", "\"X\""]);
    let t = HEAD.replace("SIZE 4 4 4", "SIZE 4 4 3") + "DATA ascii\n1 2 3\n4 5 6\n";
    contains(
        &err(t.as_bytes()),
        &["header line 5", "field \"z\"", "SIZE 3"],
    );
    let t = HEAD.replace("SIZE 4 4 4", "SIZE 4 4 four") + "DATA ascii\n";
    contains(&err(t.as_bytes()), &["header line 4", "SIZE", "\"four\""]);
    let t = HEAD.replace("COUNT 1 1 1", "COUNT 1 1") + "DATA ascii\n";
    contains(
        &err(t.as_bytes()),
        &["header line 6", "COUNT", "2 values for 3 FIELDS"],
    );
}

#[test]
fn missing_or_unusable_xyz() {
    let t = HEAD.replace("FIELDS x y z", "FIELDS x y w") + "DATA ascii\n1 2 3\n4 5 6\n";
    contains(&err(t.as_bytes()), &["header line 3", "no field \"z\""]);
    let t = HEAD.replace("TYPE F F F", "TYPE F U F") + "DATA ascii\n1 2 3\n4 5 6\n";
    contains(
        &err(t.as_bytes()),
        &["header line 3", "\"y\"", "F 4 or F 8"],
    );
}

#[test]
fn points_disagreeing_with_width_times_height() {
    let t = HEAD.replace("POINTS 2", "POINTS 3") + "DATA ascii\n1 2 3\n4 5 6\n";
    contains(
        &err(t.as_bytes()),
        &["header line 10", "POINTS 3", "WIDTH 2 x HEIGHT 1 = 2"],
    );
}

#[test]
fn header_value_problems() {
    let t = HEAD.replace("WIDTH 2", "WIDTH -2") + "DATA ascii\n";
    contains(&err(t.as_bytes()), &["header line 7", "WIDTH", "\"-2\""]);
    let t = HEAD.replace("VIEWPOINT 0 0 0 1 0 0 0", "VIEWPOINT 0 0 0 1 0 0") + "DATA ascii\n";
    contains(
        &err(t.as_bytes()),
        &["header line 9", "VIEWPOINT", "expected 7 values"],
    );
    let t = HEAD.replace("VIEWPOINT 0 0 0 1 0 0 0", "VIEWPOINT 0 0 0 0 0 0 0") + "DATA ascii\n";
    contains(&err(t.as_bytes()), &["header line 9", "quaternion is zero"]);
    contains(&err(HEAD.as_bytes()), &["no DATA line"]);
    let t = HEAD.replace("FIELDS x y z\n", "") + "DATA ascii\n";
    contains(&err(t.as_bytes()), &["FIELDS", "missing"]);
    let mut b = HEAD.as_bytes().to_vec();
    b.splice(0..0, [0xff, 0xfe, b'\n']);
    contains(&err(&b), &["header line 1", "not text (invalid UTF-8)"]);
}

#[test]
fn unsupported_data_kind() {
    let t = HEAD.to_string() + "DATA binary_zstd\n";
    contains(
        &err(t.as_bytes()),
        &["header line 11", "unsupported DATA kind \"binary_zstd\""],
    );
}

#[test]
fn ascii_non_numeric_value_names_line_and_column() {
    let t = HEAD.to_string() + "DATA ascii\n1 2 3\n4  5.x 6\n";
    contains(
        &err(t.as_bytes()),
        &["line 13, column 4", "\"5.x\"", "field y", "not a number"],
    );
    // Skipped fields are checked too.
    let t = HEAD
        .replace("FIELDS x y z", "FIELDS x y z i")
        .replace("SIZE 4 4 4", "SIZE 4 4 4 1")
        .replace("TYPE F F F", "TYPE F F F U")
        .replace("COUNT 1 1 1", "COUNT 1 1 1 1")
        + "DATA ascii\n1 2 3 4\n4 5 6 red\n";
    contains(
        &err(t.as_bytes()),
        &["line 13, column 7", "\"red\"", "field i"],
    );
}

#[test]
fn ascii_wrong_value_count_and_line_count() {
    let t = HEAD.to_string() + "DATA ascii\n1 2 3\n4 5\n";
    contains(
        &err(t.as_bytes()),
        &["line 13", "2 values on this line", "need 3"],
    );
    let t = HEAD.to_string() + "DATA ascii\n1 2 3 9\n4 5 6\n";
    contains(
        &err(t.as_bytes()),
        &["line 12, column 7", "4 values on this line"],
    );
    let t = HEAD.to_string() + "DATA ascii\n1 2 3\n";
    contains(&err(t.as_bytes()), &["ends after 1 points, POINTS says 2"]);
    let t = HEAD.to_string() + "DATA ascii\n1 2 3\n4 5 6\n7 8 9\n";
    contains(
        &err(t.as_bytes()),
        &["line 14", "more ascii data lines than POINTS 2"],
    );
}

#[test]
fn truncated_binary() {
    let b = two_points(Encoding::Binary);
    let data_start = b.len() - 24;
    let msg = err(&b[..b.len() - 5]);
    contains(
        &msg,
        &[
            &format!("byte offset {}", data_start + 12),
            "truncated data",
            "needs 24 bytes, only 19 left",
            "point 1 of POINTS 2",
        ],
    );
}

#[test]
fn truncated_compressed() {
    let b = two_points(Encoding::BinaryCompressed);
    let start = b
        .windows(23)
        .position(|w| w == b"DATA binary_compressed\n")
        .unwrap()
        + 23;
    let msg = err(&b[..start + 5]);
    contains(
        &msg,
        &[
            &format!("byte offset {start}"),
            "size words",
            "needs 8 bytes, only 5 left",
        ],
    );
    let msg = err(&b[..b.len() - 1]);
    contains(
        &msg,
        &[
            &format!("byte offset {}", start + 8),
            "truncated data",
            "the LZF block",
        ],
    );
}

#[test]
fn bad_lzf_blocks() {
    let start_of = |b: &[u8]| {
        b.windows(23)
            .position(|w| w == b"DATA binary_compressed\n")
            .unwrap()
            + 23
    };
    let with_block = |block: &[u8], size: u32| {
        let mut b = two_points(Encoding::BinaryCompressed);
        let s = start_of(&b);
        b.truncate(s);
        b.extend_from_slice(&(block.len() as u32).to_le_bytes());
        b.extend_from_slice(&size.to_le_bytes());
        b.extend_from_slice(block);
        (b, s)
    };
    // Uncompressed size disagreeing with POINTS x 12.
    let (b, s) = with_block(&[0, 1], 20);
    contains(
        &err(&b),
        &[
            &format!("byte offset {}", s + 4),
            "says 20 bytes uncompressed",
            "need 24",
        ],
    );
    // A back reference before the start of the output.
    let (b, s) = with_block(
        &[
            0,
            7,
            0b001_00000,
            5,
            19,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
        ],
        24,
    );
    contains(
        &err(&b),
        &[
            &format!("byte offset {}", s + 8),
            "binary_compressed block",
            "before the start of the output",
        ],
    );
    // A stream that ends early.
    let (b, _) = with_block(&[23, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0], 24);
    contains(
        &err(&b),
        &["literal run of 24 bytes", "past the end of the block"],
    );
    let (b, _) = with_block(&[9, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0], 24);
    contains(&err(&b), &["decodes to 10 bytes, its header says 24"]);
}

#[test]
fn failed_read_leaves_the_cloud_empty() {
    let mut cloud = PointCloud::from_points(vec![Point::origin(); 5]);
    let t = HEAD.to_string() + "DATA ascii\n1 2 3\n4 5 x\n";
    let e = PcdReader::new()
        .parse_into(t.as_bytes(), "bad.pcd", &mut cloud)
        .unwrap_err();
    assert!(matches!(e.kind(), PcdErrorKind::NotANumber { .. }));
    assert_eq!(
        e.location(),
        Location::Line {
            line: 13,
            column: 5
        }
    );
    assert!(cloud.is_empty() && cloud.width == 0);
}

#[test]
fn writing_an_inconsistent_cloud_is_an_error() {
    let mut c = PointCloud::from_points(vec![Point::origin(); 3]);
    c.width = 2;
    let e = write_pcd_to(Vec::new(), "out.pcd", &c, Encoding::Binary).unwrap_err();
    contains(
        &e.to_string(),
        &["out.pcd", "3 points but width 2 x height 1"],
    );
}

#[test]
fn more_header_problems_name_the_line() {
    let t = HEAD.replace("COUNT 1 1 1", "COUNT 1 0 1") + "DATA ascii\n";
    contains(&err(t.as_bytes()), &["header line 6", "COUNT", "\"0\""]);
    let t = HEAD.replace("FIELDS x y z", "FIELDS x y x") + "DATA ascii\n";
    contains(
        &err(t.as_bytes()),
        &["header line 3", "\"x\" appears twice"],
    );
    let t = "FIELDS x y z\nDATA ascii\n";
    contains(&err(t.as_bytes()), &["POINTS", "point count is unknown"]);
    let t = HEAD.replace("POINTS 2", "POINTS 2 3") + "DATA ascii\n";
    contains(
        &err(t.as_bytes()),
        &["header line 10", "POINTS", "expected one value, found 2"],
    );
    let t = HEAD.replace("VIEWPOINT 0 0 0 1 0 0 0", "VIEWPOINT 0 0 nan 1 0 0 0") + "DATA ascii\n";
    contains(
        &err(t.as_bytes()),
        &["header line 9", "\"nan\" is not a finite number"],
    );
    let t = HEAD.replace("TYPE F F F", "TYPE F F FF") + "DATA ascii\n";
    contains(
        &err(t.as_bytes()),
        &["header line 5", "\"FF\" is not a field type"],
    );
}

#[test]
fn non_text_ascii_data_line() {
    let mut b = (HEAD.to_string() + "DATA ascii\n1 2 3\n").into_bytes();
    b.extend_from_slice(&[0xff, b' ', b'1', b'\n']);
    contains(&err(&b), &["line 13, column 1", "not text (invalid UTF-8)"]);
}

#[test]
fn write_errors_name_the_file() {
    let c = PointCloud::from_points(vec![Point::origin()]);
    let e = maploc_formats::pcd::write_pcd("/nonexistent/dir/out.pcd", &c, Encoding::Binary)
        .unwrap_err()
        .to_string();
    contains(&e, &["/nonexistent/dir/out.pcd", "cannot create"]);
    let mut c = c;
    c.viewpoint.translation.vector.y = f32::INFINITY;
    let e = write_pcd_to(Vec::new(), "vp.pcd", &c, Encoding::Ascii)
        .unwrap_err()
        .to_string();
    contains(&e, &["vp.pcd", "viewpoint is not finite"]);
}
