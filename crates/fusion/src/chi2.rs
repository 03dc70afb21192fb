//! Chi-square quantiles for the innovation gate, from a table: the params validate the
//! configured probability against it and the IMU side gates with it.

/// Chi-square quantile for `dof` in 1..=6 at probability 0.95, 0.99 or 0.999 (table values).
pub fn chi2_quantile(dof: usize, p: f64) -> Option<f64> {
    const P95: [f64; 6] = [3.841, 5.991, 7.815, 9.488, 11.070, 12.592];
    const P99: [f64; 6] = [6.635, 9.210, 11.345, 13.277, 15.086, 16.812];
    const P999: [f64; 6] = [10.828, 13.816, 16.266, 18.467, 20.515, 22.458];
    if !(1..=6).contains(&dof) {
        return None;
    }
    let table = if (p - 0.95).abs() < 1e-9 {
        &P95
    } else if (p - 0.99).abs() < 1e-9 {
        &P99
    } else if (p - 0.999).abs() < 1e-9 {
        &P999
    } else {
        return None;
    };
    Some(table[dof - 1])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_table_values_and_unknown_ones_are_none() {
        assert_eq!(chi2_quantile(6, 0.999), Some(22.458));
        assert_eq!(chi2_quantile(3, 0.95), Some(7.815));
        assert_eq!(chi2_quantile(0, 0.95), None);
        assert_eq!(chi2_quantile(3, 0.9), None);
    }
}
