//! MAVLink's covariance layout: the row-major upper triangle of a 6x6 matrix in 21 floats, the
//! diagonal at 0, 6, 11, 15, 18, 20; NaN in element 0 means "unknown" (zeros would be taken as
//! perfect certainty).

use nalgebra::Matrix6;

/// "Unknown": NaN in element 0, the rest ignored by receivers.
pub const UNKNOWN: [f32; 21] = {
    let mut c = [0.0f32; 21];
    c[0] = f32::NAN;
    c
};

/// Index of `(i, j)`, `i <= j < 6`, in the packed triangle.
pub const fn upper_index(i: usize, j: usize) -> usize {
    i * 6 - i * i.saturating_sub(1) / 2 + (j - i)
}

/// The upper triangle of `m`, row by row.
pub fn pack_upper_triangle(m: &Matrix6<f64>) -> [f32; 21] {
    let mut out = [0.0f32; 21];
    let mut k = 0;
    for i in 0..6 {
        for j in i..6 {
            out[k] = m[(i, j)] as f32;
            k += 1;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_diagonal_sits_where_the_spec_says() {
        let d: Vec<usize> = (0..6).map(|i| upper_index(i, i)).collect();
        assert_eq!(d, [0, 6, 11, 15, 18, 20]);
        assert_eq!(upper_index(0, 5), 5);
        assert_eq!(upper_index(1, 2), 7);
        assert_eq!(upper_index(4, 5), 19);
    }

    #[test]
    fn packing_walks_rows_of_the_upper_triangle() {
        let m = Matrix6::from_fn(|i, j| (10 * i + j) as f64);
        let p = pack_upper_triangle(&m);
        for i in 0..6 {
            for j in i..6 {
                assert_eq!(p[upper_index(i, j)], (10 * i + j) as f32);
            }
        }
        assert!(UNKNOWN[0].is_nan() && UNKNOWN[1..].iter().all(|v| *v == 0.0));
    }
}
