//! The Cholesky factorisation L Lᵀ of a small dense symmetric positive
//! definite matrix, in place, and its solve: the reduced mass matrix of a
//! robot with mimic joints ([`crate::dynamics::mimic`]) and the innovation
//! covariance of online adaptation ([`crate::sim::adaptation`]).

/// Lower Cholesky factor of the n × n symmetric positive definite `s`, in place (row-major, lower triangle).
pub(crate) fn cholesky_in_place(s: &mut [f64], n: usize) -> std::result::Result<(), ()> {
    for j in 0..n {
        let mut d = s[j * n + j];
        for k in 0..j {
            d -= s[j * n + k] * s[j * n + k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return Err(());
        }
        let d = d.sqrt();
        s[j * n + j] = d;
        for i in j + 1..n {
            let mut v = s[i * n + j];
            for k in 0..j {
                v -= s[i * n + k] * s[j * n + k];
            }
            s[i * n + j] = v / d;
        }
    }
    Ok(())
}

/// Solve L Lᵀ x = b in place for the factor of [`cholesky_in_place`].
pub(crate) fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        let mut v = b[i];
        for k in 0..i {
            v -= l[i * n + k] * b[k];
        }
        b[i] = v / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut v = b[i];
        for k in i + 1..n {
            v -= l[k * n + i] * b[k];
        }
        b[i] = v / l[i * n + i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cholesky_solve_inverts() {
        let a = [4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0];
        let mut l = a;
        cholesky_in_place(&mut l, 3).unwrap();
        let mut x = [1.0, -2.0, 0.5];
        cholesky_solve(&l, 3, &mut x);
        for i in 0..3 {
            let ax: f64 = (0..3).map(|j| a[i * 3 + j] * x[j]).sum();
            assert!((ax - [1.0, -2.0, 0.5][i]).abs() < 1e-12);
        }
        assert!(cholesky_in_place(&mut [1.0, 2.0, 2.0, 1.0], 2).is_err());
    }
}
