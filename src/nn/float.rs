//! The float types the networks run in: [`Float`], implemented for `f32` and `f64` only.
//!
//! The network code is generic over [`Float`], so training can run in [`crate::nn::Real`] while
//! the golden tests run in f64. The trait carries what differs between the two widths: the
//! conversions from and to f64, the little-endian byte form used on disk, the GEMM entry point
//! (`nn::gemm`'s `sgemm` or `dgemm`) and a fast, vectorisable `tanh`.
//!
//! The `tanh` here is not the C library's: that one costs about 20 ns a call and cannot be
//! vectorised, which would make it the largest cost of a training update. This one is
//! branch-free (so the compiler vectorises the loops over it), accurate to a couple of units in
//! the last place (worst relative error found 4.5e-16 in f64, 1.7e-7 in f32, against
//! `f64::tanh`), and propagates NaN. The slice loops are compiled three times (baseline,
//! AVX2, AVX-512F) and picked at run time, so the binary stays portable; no FMA is used, so
//! all three give the same bits.

use std::fmt::Debug;

mod sealed {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for f64 {}
}

/// A float type the networks can run in: `f32` or `f64`.
pub trait Float:
    nalgebra::RealField + Copy + Default + Debug + Send + Sync + sealed::Sealed + 'static
{
    /// The type's name as written in file metadata: `"f32"` or `"f64"`.
    const NAME: &'static str;
    /// Size of one value in bytes.
    const BYTES: usize;

    /// The nearest value of this type to `x`.
    fn of_f64(x: f64) -> Self;
    /// This value as f64 (exact).
    fn as_f64(self) -> f64;
    /// Append the little-endian bytes of `values` to `out`.
    fn encode_le(values: &[Self], out: &mut Vec<u8>);
    /// Decode little-endian bytes (`bytes.len()` a multiple of [`Float::BYTES`]).
    fn decode_le(bytes: &[u8]) -> Vec<Self>;
    /// tanh of one value (the vectorisable approximation described in the module doc).
    fn fast_tanh(self) -> Self;
    /// `xs[i] <- tanh(xs[i])` for every element.
    fn tanh_in_place(xs: &mut [Self]);
    /// tanh of one value by the cheaper rational approximation of `network.tanh = "fast"`
    /// (`tanh_rational_body` in this module; not bit-identical to [`Float::fast_tanh`]).
    fn tanh_rational(self) -> Self;
    /// `xs[i] <- tanh_rational(xs[i])` for every element.
    fn tanh_rational_in_place(xs: &mut [Self]);

    /// `C <- alpha A B + beta C` for strided matrices: A is m x k, B is k x n, C is m x n, with
    /// element (i, j) of A at `a + i rsa + j csa` (likewise B and C). C is not read when beta is
    /// zero.
    ///
    /// The arguments are those of `nn::gemm`'s `sgemm`/`dgemm` (BLAS-like, as matrixmultiply's
    /// were), passed through unchanged (hence their number).
    ///
    /// # Safety
    /// Every element addressed must lie inside a live allocation, and C must not overlap A or B.
    #[allow(clippy::too_many_arguments)]
    #[doc(hidden)]
    unsafe fn gemm_raw(
        m: usize,
        k: usize,
        n: usize,
        alpha: Self,
        a: *const Self,
        rsa: isize,
        csa: isize,
        b: *const Self,
        rsb: isize,
        csb: isize,
        beta: Self,
        c: *mut Self,
        rsc: isize,
        csc: isize,
    );
}

/// tanh(|x|) = -e / (2 + e) with e = expm1(-2|x|), computed as 2^k p(r) + (2^k - 1) so that no
/// cancellation occurs; the f32 and f64 versions differ only in constants and degree.
macro_rules! fast_tanh_body {
    ($x:expr, $t:ty, $mant:expr, $bias:expr, $clamp:expr,
     $shifter:expr, $ln2_hi:expr, $ln2_lo:expr, $coeffs:expr) => {{
        let x: $t = $x;
        let ax = x.abs();
        // tanh rounds to 1 beyond the clamp; NaN also takes this branch and is restored below.
        let ax = if ax < $clamp { ax } else { $clamp };
        let y = -2.0 * ax;
        // k = round(y / ln 2) by the shifter trick (vectorisable, unlike `round`).
        let shifted = y * std::f64::consts::LOG2_E as $t + $shifter;
        let kf = shifted - $shifter;
        // k itself sits in the low mantissa bits of `shifted`: no float-to-int conversion
        // (which would not vectorise).
        let k_bits = shifted.to_bits().wrapping_sub(($shifter as $t).to_bits());
        let r = (y - kf * $ln2_hi) - kf * $ln2_lo;
        // expm1(r) = r (1 + r/2 + r^2/6 + ...), |r| <= ln2 / 2; Horner from the top term.
        let coeffs: &[$t] = &$coeffs;
        let mut p: $t = 0.0;
        for &c in coeffs.iter().rev() {
            p = p * r + c;
        }
        let p = p * r;
        let two_k = <$t>::from_bits(k_bits.wrapping_add($bias) << $mant);
        let e = two_k * p + (two_k - 1.0);
        let t = (-e / (2.0 + e)).copysign(x);
        if x.is_nan() { x } else { t }
    }};
}

/// Reciprocal factorials 1/1!, 1/2!, ... 1/n! as coefficient lists.
macro_rules! inv_fact {
    (f32) => {
        [
            1.0,
            1.0 / 2.0,
            1.0 / 6.0,
            1.0 / 24.0,
            1.0 / 120.0,
            1.0 / 720.0,
            1.0 / 5040.0,
        ]
    };
    (f64) => {
        [
            1.0,
            1.0 / 2.0,
            1.0 / 6.0,
            1.0 / 24.0,
            1.0 / 120.0,
            1.0 / 720.0,
            1.0 / 5040.0,
            1.0 / 40320.0,
            1.0 / 362880.0,
            1.0 / 3628800.0,
            1.0 / 39916800.0,
            1.0 / 479001600.0,
            1.0 / 6227020800.0,
        ]
    };
}

#[inline(always)]
fn tanh_f32(x: f32) -> f32 {
    // Degree 7 for f32: truncation error below 2e-8 relative on |r| <= ln2/2.
    fast_tanh_body!(
        x,
        f32,
        23,
        127,
        9.0f32,
        12_582_912.0f32,
        355.0f32 / 512.0,
        -2.121_944_4e-4f32,
        inv_fact!(f32)
    )
}

#[inline(always)]
fn tanh_f64(x: f64) -> f64 {
    // Degree 13 for f64: truncation error below 2e-17 relative on |r| <= ln2/2.
    fast_tanh_body!(
        x,
        f64,
        52,
        1023,
        20.0f64,
        6_755_399_441_055_744.0f64,
        6.931_471_803_691_238e-1f64,
        1.908_214_929_270_587_7e-10f64,
        inv_fact!(f64)
    )
}

#[inline(always)]
fn tanh_loop_f32(xs: &mut [f32]) {
    for x in xs {
        *x = tanh_f32(*x);
    }
}

#[inline(always)]
fn tanh_loop_f64(xs: &mut [f64]) {
    for x in xs {
        *x = tanh_f64(*x);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn tanh_loop_f32_avx2(xs: &mut [f32]) {
    tanh_loop_f32(xs)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn tanh_loop_f32_avx512(xs: &mut [f32]) {
    tanh_loop_f32(xs)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn tanh_loop_f64_avx2(xs: &mut [f64]) {
    tanh_loop_f64(xs)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn tanh_loop_f64_avx512(xs: &mut [f64]) {
    tanh_loop_f64(xs)
}

/// tanh(x) ~ x p(x^2) / q(x^2), p of degree 6 and q of degree 3 in x^2 (the 13/6 rational
/// approximation of Eigen's `ptanh_float`), on x clamped to +-7.905 (where it reaches 1 in f32),
/// and x itself for |x| < 4e-4 (where tanh x = x to f32 precision). About half the operations
/// of `fast_tanh_body` and no exponent manipulation; its accuracy is that of the fit (worst
/// relative error measured 3.6e-7 in f32 and 2.6e-7 in f64, against `f64::tanh`, in the unit tests).
/// NaN stays NaN. The same numbers whichever of the compiled loops runs (no FMA).
macro_rules! tanh_rational_body {
    ($x:expr, $t:ty) => {{
        let x: $t = $x;
        const CLAMP: $t = 7.905_311_107_635_498;
        let xc = if x.abs() < CLAMP {
            x
        } else {
            CLAMP.copysign(x)
        };
        let x2 = xc * xc;
        let mut p: $t = x2 * -2.760_768_477_423_55e-16 + 2.000_187_904_824_77e-13;
        p = p * x2 + -8.604_671_522_137_35e-11;
        p = p * x2 + 5.122_297_090_371_14e-8;
        p = p * x2 + 1.485_722_357_179_79e-5;
        p = p * x2 + 6.372_619_288_754_36e-4;
        p = p * x2 + 4.893_524_558_917_86e-3;
        let p = p * xc;
        let mut q: $t = x2 * 1.198_258_394_667_02e-6 + 1.185_347_056_866_54e-4;
        q = q * x2 + 2.268_434_632_439_00e-3;
        q = q * x2 + 4.893_525_185_543_85e-3;
        let t = p / q;
        // One comparison for both: false for NaN (kept) and for |x| < 4e-4 (tanh x = x).
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        let keep_x = !(x.abs() >= 4e-4);
        if keep_x { x } else { t }
    }};
}

#[inline(always)]
#[allow(clippy::excessive_precision)] // the f64 version's digits, rounded to f32 here
fn tanh_rational_f32(x: f32) -> f32 {
    tanh_rational_body!(x, f32)
}

#[inline(always)]
fn tanh_rational_f64(x: f64) -> f64 {
    tanh_rational_body!(x, f64)
}

/// The rational tanh's slice loop of one float type, compiled baseline, AVX2 and AVX-512F, and
/// picked at run time.
macro_rules! rational_loops {
    ($t:ty, $one:ident, $base:ident, $avx2:ident, $avx512:ident, $dispatch:ident) => {
        #[inline(always)]
        fn $base(xs: &mut [$t]) {
            for x in xs {
                *x = $one(*x);
            }
        }
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        fn $avx2(xs: &mut [$t]) {
            $base(xs)
        }
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx512f")]
        fn $avx512(xs: &mut [$t]) {
            $base(xs)
        }
        fn $dispatch(xs: &mut [$t]) {
            #[cfg(target_arch = "x86_64")]
            {
                if has_avx512() {
                    // SAFETY: the CPU supports AVX-512F (checked above).
                    unsafe { $avx512(xs) };
                    return;
                }
                if has_avx2() {
                    // SAFETY: the CPU supports AVX2 (checked above).
                    unsafe { $avx2(xs) };
                    return;
                }
            }
            $base(xs)
        }
    };
}

rational_loops!(
    f32,
    tanh_rational_f32,
    rational_loop_f32,
    rational_loop_f32_avx2,
    rational_loop_f32_avx512,
    rational_in_place_f32
);
rational_loops!(
    f64,
    tanh_rational_f64,
    rational_loop_f64,
    rational_loop_f64_avx2,
    rational_loop_f64_avx512,
    rational_in_place_f64
);

/// True when the running CPU has AVX-512F (checked once, then cached by std). Only x86_64
/// has the wide loops; other targets (the Jetson's aarch64) use the portable ones.
#[cfg(target_arch = "x86_64")]
#[inline]
pub(crate) fn has_avx512() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
}

/// True when the running CPU has AVX2 (checked once, then cached by std).
#[cfg(target_arch = "x86_64")]
#[inline]
pub(crate) fn has_avx2() -> bool {
    std::arch::is_x86_feature_detected!("avx2")
}

impl Float for f32 {
    const NAME: &'static str = "f32";
    const BYTES: usize = 4;

    #[inline]
    fn of_f64(x: f64) -> Self {
        x as f32
    }
    #[inline]
    fn as_f64(self) -> f64 {
        f64::from(self)
    }
    fn encode_le(values: &[Self], out: &mut Vec<u8>) {
        out.reserve(values.len() * 4);
        for v in values {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    fn decode_le(bytes: &[u8]) -> Vec<Self> {
        bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    }
    #[inline]
    fn fast_tanh(self) -> Self {
        tanh_f32(self)
    }
    #[inline]
    fn tanh_rational(self) -> Self {
        tanh_rational_f32(self)
    }
    fn tanh_rational_in_place(xs: &mut [Self]) {
        rational_in_place_f32(xs)
    }
    fn tanh_in_place(xs: &mut [Self]) {
        #[cfg(target_arch = "x86_64")]
        {
            if has_avx512() {
                // SAFETY: the CPU supports AVX-512F (checked above).
                unsafe { tanh_loop_f32_avx512(xs) };
                return;
            }
            if has_avx2() {
                // SAFETY: the CPU supports AVX2 (checked above).
                unsafe { tanh_loop_f32_avx2(xs) };
                return;
            }
        }
        tanh_loop_f32(xs)
    }
    unsafe fn gemm_raw(
        m: usize,
        k: usize,
        n: usize,
        alpha: Self,
        a: *const Self,
        rsa: isize,
        csa: isize,
        b: *const Self,
        rsb: isize,
        csb: isize,
        beta: Self,
        c: *mut Self,
        rsc: isize,
        csc: isize,
    ) {
        // SAFETY: forwarded from the caller's contract.
        unsafe {
            crate::nn::gemm::sgemm(m, k, n, alpha, a, rsa, csa, b, rsb, csb, beta, c, rsc, csc)
        }
    }
}

impl Float for f64 {
    const NAME: &'static str = "f64";
    const BYTES: usize = 8;

    #[inline]
    fn of_f64(x: f64) -> Self {
        x
    }
    #[inline]
    fn as_f64(self) -> f64 {
        self
    }
    fn encode_le(values: &[Self], out: &mut Vec<u8>) {
        out.reserve(values.len() * 8);
        for v in values {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    fn decode_le(bytes: &[u8]) -> Vec<Self> {
        bytes
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect()
    }
    #[inline]
    fn fast_tanh(self) -> Self {
        tanh_f64(self)
    }
    #[inline]
    fn tanh_rational(self) -> Self {
        tanh_rational_f64(self)
    }
    fn tanh_rational_in_place(xs: &mut [Self]) {
        rational_in_place_f64(xs)
    }
    fn tanh_in_place(xs: &mut [Self]) {
        #[cfg(target_arch = "x86_64")]
        {
            if has_avx512() {
                // SAFETY: the CPU supports AVX-512F (checked above).
                unsafe { tanh_loop_f64_avx512(xs) };
                return;
            }
            if has_avx2() {
                // SAFETY: the CPU supports AVX2 (checked above).
                unsafe { tanh_loop_f64_avx2(xs) };
                return;
            }
        }
        tanh_loop_f64(xs)
    }
    unsafe fn gemm_raw(
        m: usize,
        k: usize,
        n: usize,
        alpha: Self,
        a: *const Self,
        rsa: isize,
        csa: isize,
        b: *const Self,
        rsb: isize,
        csb: isize,
        beta: Self,
        c: *mut Self,
        rsc: isize,
        csc: isize,
    ) {
        // SAFETY: forwarded from the caller's contract.
        unsafe {
            crate::nn::gemm::dgemm(m, k, n, alpha, a, rsa, csa, b, rsb, csb, beta, c, rsc, csc)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points covering small, moderate, large and saturated arguments of both signs.
    fn grid() -> Vec<f64> {
        let mut xs = vec![
            0.0, -0.0, 1e-300, 1e-30, 1e-10, 1e-5, 0.3465, 0.3466, 19.0, 25.0, 1e6,
        ];
        let mut x = -22.0;
        while x < 22.0 {
            xs.push(x);
            x += 0.000_37;
        }
        let neg: Vec<f64> = xs.iter().map(|x| -x).collect();
        xs.extend(neg);
        xs
    }

    #[test]
    fn tanh_f64_is_accurate_to_a_few_ulp() {
        let mut worst = 0.0f64;
        for x in grid() {
            let exact = x.tanh();
            let got = tanh_f64(x);
            let rel = if exact == 0.0 {
                got.abs()
            } else {
                ((got - exact) / exact).abs()
            };
            worst = worst.max(rel);
            assert_eq!(
                got.is_sign_negative(),
                exact.is_sign_negative(),
                "sign at {x}"
            );
        }
        assert!(worst < 5e-16, "worst relative error {worst:e}");
    }

    #[test]
    fn tanh_f32_is_accurate_to_a_few_ulp() {
        let mut worst = 0.0f64;
        for x in grid() {
            let xf = x as f32;
            let exact = f64::from(xf).tanh();
            let got = f64::from(tanh_f32(xf));
            let rel = if exact == 0.0 {
                got.abs()
            } else {
                ((got - exact) / exact).abs()
            };
            worst = worst.max(rel);
        }
        assert!(
            worst < 4.0 * f64::from(f32::EPSILON),
            "worst relative error {worst:e}"
        );
    }

    #[test]
    fn rational_tanh_error_against_f64_tanh() {
        let (mut w32, mut w64, mut abs32) = (0.0f64, 0.0f64, 0.0f64);
        for x in grid() {
            let xf = x as f32;
            let exact = f64::from(xf).tanh();
            let got = f64::from(tanh_rational_f32(xf));
            w32 = w32.max(((got - exact) / exact.abs().max(1e-300)).abs());
            abs32 = abs32.max((got - exact).abs());
            let e64 = x.tanh();
            w64 = w64.max(((tanh_rational_f64(x) - e64) / e64.abs().max(1e-300)).abs());
        }
        eprintln!(
            "rational tanh: worst relative error f32 {w32:e} (absolute {abs32:e}), f64 {w64:e}"
        );
        assert!(
            w32 < 5e-7 && abs32 < 5e-7,
            "f32: {w32:e} relative, {abs32:e} absolute"
        );
        assert!(w64 < 5e-7, "f64: {w64:e}");
        // Odd, saturating, NaN kept, and the slice loop gives the scalar's bits.
        assert_eq!(tanh_rational_f32(-0.7), -tanh_rational_f32(0.7));
        assert_eq!(tanh_rational_f32(f32::INFINITY), tanh_rational_f32(50.0));
        assert!((tanh_rational_f32(50.0) - 1.0).abs() <= f32::EPSILON);
        assert!(tanh_rational_f64(f64::NAN).is_nan());
        let xs: Vec<f32> = grid().into_iter().step_by(97).map(|x| x as f32).collect();
        let mut v = xs.clone();
        f32::tanh_rational_in_place(&mut v);
        assert!(
            v.iter()
                .zip(&xs)
                .all(|(a, x)| a.to_bits() == tanh_rational_f32(*x).to_bits())
        );
        assert!(
            v.iter()
                .zip(&xs)
                .all(|(a, x)| (f64::from(*a) - f64::from(*x).tanh()).abs() < 5e-7)
        );
    }

    #[test]
    fn tanh_propagates_nan_and_saturates() {
        assert!(tanh_f64(f64::NAN).is_nan());
        assert!(tanh_f32(f32::NAN).is_nan());
        assert_eq!(tanh_f64(f64::INFINITY), 1.0);
        assert_eq!(tanh_f64(f64::NEG_INFINITY), -1.0);
        assert_eq!(tanh_f32(f32::INFINITY), 1.0);
        let mut v = vec![0.5f32, f32::NAN, -3.0];
        f32::tanh_in_place(&mut v);
        assert!(v[1].is_nan());
        assert_eq!(v[0], tanh_f32(0.5));
    }

    #[test]
    fn bytes_round_trip() {
        let v = [1.5f32, -0.0, f32::MAX];
        let mut b = Vec::new();
        f32::encode_le(&v, &mut b);
        assert_eq!(<f32 as Float>::decode_le(&b), v);
        let w = [1.0e-300f64, -2.5];
        let mut b = Vec::new();
        f64::encode_le(&w, &mut b);
        assert_eq!(<f64 as Float>::decode_le(&b), w);
    }
}
