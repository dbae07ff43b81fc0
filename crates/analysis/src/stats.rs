//! Small statistics shared by the analyses that pool several training seeds: means, standard
//! errors and Student's t intervals, and the `GROUP/NAME` policy labels that form the pools.

/// The group of a policy label: the part before the first `/`, or the whole label (a policy
/// alone).
pub fn group_of(label: &str) -> &str {
    label.split_once('/').map_or(label, |(g, _)| g)
}

/// The groups of `labels` in the order their first member appears.
pub fn group_names<'a>(labels: impl IntoIterator<Item = &'a str>) -> Vec<&'a str> {
    let mut names: Vec<&str> = Vec::new();
    for l in labels {
        let g = group_of(l);
        if !names.contains(&g) {
            names.push(g);
        }
    }
    names
}

pub fn mean(xs: &[f64]) -> Option<f64> {
    (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64)
}

/// Mean and standard error of the mean (None below two values).
pub fn mean_se(xs: &[f64]) -> Option<(f64, f64)> {
    let m = mean(xs)?;
    if xs.len() < 2 {
        return None;
    }
    let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (xs.len() - 1) as f64;
    Some((m, (var / xs.len() as f64).sqrt()))
}

pub use skate_bo::special::student_t975;

/// 95 % interval of a mean over `n` runs with standard error `se`.
pub fn t_interval(m: f64, se: f64, n: usize) -> (f64, f64) {
    let h = student_t975(n.saturating_sub(1)) * se;
    (m - h, m + h)
}

/// Welch's 95 % interval of the difference of two means `a - b` from their per-run values
/// (None unless both have at least two).
pub fn welch_interval(a: &[f64], b: &[f64]) -> Option<(f64, f64, f64)> {
    let ((ma, sa), (mb, sb)) = (mean_se(a)?, mean_se(b)?);
    let (va, vb) = (sa * sa, sb * sb);
    let se = (va + vb).sqrt();
    let d = ma - mb;
    if se == 0.0 {
        return Some((d, d, d));
    }
    // Welch-Satterthwaite degrees of freedom, rounded down
    let df = (va + vb).powi(2) / (va * va / (a.len() - 1) as f64 + vb * vb / (b.len() - 1) as f64);
    let h = student_t975((df.floor() as usize).max(1)) * se;
    Some((d, d - h, d + h))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_match_hand_computed_values() {
        assert_eq!(group_of("base/s1"), "base");
        assert_eq!(group_of("lone"), "lone");
        assert_eq!(group_names(["a/1", "b/1", "a/2", "c"]), ["a", "b", "c"]);
        let (m, se) = mean_se(&[1.0, 2.0, 3.0]).unwrap();
        assert!((m - 2.0).abs() < 1e-12 && (se - (1.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!(mean_se(&[1.0]).is_none());
        let (lo, hi) = t_interval(2.0, 0.5, 3);
        assert!((hi - 2.0 - 4.303 * 0.5).abs() < 1e-12 && (2.0 - lo - 4.303 * 0.5).abs() < 1e-12);
        // equal spreads and sizes: df = 2 (n - 1) = 4
        let (d, lo, hi) = welch_interval(&[1.0, 2.0, 3.0], &[4.0, 5.0, 6.0]).unwrap();
        let se = (2.0f64 / 3.0).sqrt();
        assert!((d + 3.0).abs() < 1e-12);
        assert!((hi - (-3.0 + 2.776 * se)).abs() < 1e-9 && (lo - (-3.0 - 2.776 * se)).abs() < 1e-9);
        assert!(welch_interval(&[1.0], &[1.0, 2.0]).is_none());
        assert_eq!(student_t975(0), f64::INFINITY);
    }
}
