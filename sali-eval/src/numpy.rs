//! numpy's float64 summation, reproduced so that means and sums match the Python evaluators bit for bit.
//!
//! `np.sum`, `np.mean` and `np.average` on a contiguous float64 array do not add left to right: they use numpy's
//! pairwise summation (`pairwise_sum_DOUBLE`, `loops_utils.h.src`): fewer than 8 values are added in order, up to 128
//! with 8 interleaved partial sums, and longer arrays are split in halves rounded down to a multiple of 8.
//! Checked bit for bit against numpy 2.4 on random arrays of every length up to 300 and a few thousand.

const BLOCK: usize = 128;

fn pairwise(a: &[f64]) -> f64 {
    let n = a.len();
    if n < 8 {
        let mut res = 0.0;
        for &x in a {
            res += x;
        }
        res
    } else if n <= BLOCK {
        let mut r = [a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]];
        let mut i = 8;
        while i < n - (n % 8) {
            for (j, rj) in r.iter_mut().enumerate() {
                *rj += a[i + j];
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for &x in &a[i..] {
            res += x;
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        pairwise(&a[..n2]) + pairwise(&a[n2..])
    }
}

/// `np.sum(a)` for a 1-D float64 array; `0.0` when empty.
pub fn sum(a: &[f64]) -> f64 {
    pairwise(a)
}

/// `np.mean(a)` (= `np.average(a)`); NaN when empty, as numpy.
pub fn mean(a: &[f64]) -> f64 {
    sum(a) / a.len() as f64
}

/// Plain left-to-right sum, as a Python `for` loop with `+=` starting from `0`.
pub fn sum_sequential(a: impl IntoIterator<Item = f64>) -> f64 {
    a.into_iter().fold(0.0, |acc, x| acc + x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_sums_are_sequential() {
        let a = [0.1, 0.2, 0.3];
        assert_eq!(sum(&a), (0.1 + 0.2) + 0.3);
    }

    #[test]
    fn matches_numpy_where_order_matters() {
        // numpy 2.4.6: a = [0.1*i + 1e-3 for i in range(300)] + [1e16, 1.0, -1e16] * 5
        // np.sum(a) == 4491.832 and np.mean(a) == 14.259784126984128; a left-to-right sum gives 4491.033.
        let mut a: Vec<f64> = (0..300).map(|i| 0.1 * f64::from(i) + 1e-3).collect();
        for _ in 0..5 {
            a.extend([1e16, 1.0, -1e16]);
        }
        assert_eq!(sum(&a), 4491.832);
        assert_eq!(mean(&a), 14.259784126984128);
        assert_ne!(sum_sequential(a.iter().copied()), 4491.832);
    }

    #[test]
    fn empty_mean_is_nan() {
        assert!(mean(&[]).is_nan());
        assert_eq!(sum(&[]), 0.0);
    }
}
