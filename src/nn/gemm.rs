//! The networks' own small GEMM: `C <- alpha A B + beta C` for strided f32 and f64 matrices,
//! with no heap allocation and no packing of B (the shapes here are small: weights of 64 x 64
//! and less, batches of 64 to 256 columns).
//!
//! **Arithmetic.** Every element of C is computed the same way wherever it lies in C (full
//! tile or edge, first or last part of a split): one accumulator starting at +0, then
//! `acc <- a_ik b_kj + acc` for k in order, then `c <- alpha acc` when beta is zero (C is not
//! read, so NaN garbage is overwritten, as BLAS does) or `c <- alpha acc + beta c`. So a GEMM
//! over some columns (or rows) of C gives the bits the whole GEMM gives there, which is what
//! makes the split kernels of [`crate::nn::kernels`] bit-identical for every thread count.
//!
//! The implementations, picked per call by the CPU (detected once per process):
//!
//! * x86_64 with AVX-512F (this project's build machines), else with AVX2 and FMA: every
//!   multiply-add is fused (one rounding), in 16-, 8- or 4-lane registers or scalar, which all
//!   give the same bits; `alpha acc + beta c` is `fma(alpha, acc, beta c)`. These are the
//!   operations and the order of matrixmultiply's FMA and AVX-512 kernels (0.3) when alpha is 1
//!   and beta 0 (all of training's GEMMs) and k is at most its block of 256, so training at
//!   batch sizes up to 256 gives the same bits as before on such a CPU (beyond, the weight
//!   gradients round differently: matrixmultiply restarted its accumulators every 256 k). (Under valgrind, which has no AVX-512, the AVX2 path runs, same bits.)
//! * anything else: the portable kernel, plain multiplies and adds (two roundings each, which
//!   LLVM vectorises for the baseline target). Its bits differ from the fused paths', but are
//!   the same wherever an element lies, as there.
//!
//! **Method.** C is taken with unit row stride (the problem is transposed, `C^T = B^T A^T`, when
//! only its column stride is 1). It is computed in tiles of MR rows x NR columns held in
//! registers (AVX-512: 32 x 12, AVX2: 16 x 6, f32; half the rows in f64); for each k the tile
//! loads MR consecutive values of A's column k and broadcasts NR values of B's row k. A is read
//! in place when its row stride is 1 (the backward passes' `W^T`, the weight gradients' inputs):
//! full vectors, the last partial panel by masked loads. Otherwise (the forward pass's row-major
//! `W`) each panel of MR rows is first copied, transposed, into a stack buffer when k is at most
//! [`KMAX`]; beyond that a scalar loop with the same arithmetic runs. B is never copied and may
//! have any strides; the last tile of a panel computes up to NR columns (repeating the last real
//! one) and stores only the real ones. Nothing is allocated on the heap.

use crate::nn::float::Float;

/// Columns of C per register tile of the portable kernel.
const NR: usize = 6;
/// Largest k for which an A panel is copied to the stack; larger ones take the scalar loop.
const KMAX: usize = 512;

/// One GEMM's arguments: C (m x n) <- alpha A (m x k) B (k x n) + beta C, element (i, j) of A at
/// `a + i rsa + j csa` (likewise B and C).
#[derive(Clone, Copy, Debug)]
struct Problem<T> {
    m: usize,
    k: usize,
    n: usize,
    alpha: T,
    a: *const T,
    rsa: isize,
    csa: isize,
    b: *const T,
    rsb: isize,
    csb: isize,
    beta: T,
    c: *mut T,
    rsc: isize,
    csc: isize,
}

impl<T: Copy> Problem<T> {
    /// The same product with C given unit row stride where possible: `C^T = B^T A^T` when only
    /// C's column stride is 1. Depends on the strides only, never on the sizes.
    fn oriented(self) -> Self {
        if self.rsc != 1 && self.csc == 1 {
            Problem {
                m: self.n,
                n: self.m,
                a: self.b,
                rsa: self.csb,
                csa: self.rsb,
                b: self.a,
                rsb: self.csa,
                csb: self.rsa,
                rsc: self.csc,
                csc: self.rsc,
                ..self
            }
        } else {
            self
        }
    }
}

/// The public entry point for one float type: build the [`Problem`], orient it, and run the
/// widest engine the CPU has (AVX-512F, AVX2+FMA, portable).
macro_rules! entry {
    ($(#[$doc:meta])* $name:ident, $t:ty) => {
        $(#[$doc])*
        #[allow(clippy::too_many_arguments)]
        pub(crate) unsafe fn $name(
            m: usize,
            k: usize,
            n: usize,
            alpha: $t,
            a: *const $t,
            rsa: isize,
            csa: isize,
            b: *const $t,
            rsb: isize,
            csb: isize,
            beta: $t,
            c: *mut $t,
            rsc: isize,
            csc: isize,
        ) {
            let p = Problem {
                m,
                k,
                n,
                alpha,
                a,
                rsa,
                csa,
                b,
                rsb,
                csb,
                beta,
                c,
                rsc,
                csc,
            };
            let p = p.oriented();
            #[cfg(target_arch = "x86_64")]
            {
                if has_avx512() && p.k > 0 && (p.rsa == 1 || p.k <= KMAX) {
                    // SAFETY: the CPU has AVX-512F and FMA (checked); k > 0 and A in place or
                    // short enough for the stack panel (checked); the addresses are the
                    // caller's guarantee.
                    unsafe { avx512::$name(p) };
                    return;
                }
                if has_avx2_fma() {
                    // SAFETY: the CPU has AVX2 and FMA (checked); the addresses are the
                    // caller's guarantee.
                    unsafe { avx2::$name(p) };
                    return;
                }
            }
            // SAFETY: the caller's guarantee.
            unsafe { portable(p) }
        }
    };
}

entry!(
    /// `C <- alpha A B + beta C` in f32 (see the module doc). C is not read when beta is zero.
    ///
    /// # Safety
    /// Every element addressed by the sizes and strides lies inside a live allocation, and C
    /// does not overlap A or B (nor itself: distinct (i, j) address distinct elements).
    sgemm,
    f32
);
entry!(
    /// `C <- alpha A B + beta C` in f64, as [`sgemm`].
    ///
    /// # Safety
    /// As [`sgemm`].
    dgemm,
    f64
);

/// True when the running CPU has AVX2 and FMA (checked once, then cached by std).
#[cfg(target_arch = "x86_64")]
#[inline]
pub(crate) fn has_avx2_fma() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

/// True when the running CPU has AVX-512F and FMA (checked once, then cached by std).
#[cfg(target_arch = "x86_64")]
#[inline]
pub(crate) fn has_avx512() -> bool {
    std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("fma")
}

/// Rows per tile of the portable kernel.
const MR_P: usize = 8;

/// The portable GEMM: tiles of [`MR_P`] x [`NR`] in plain arrays (LLVM vectorises the rows),
/// A panels always copied to the stack (zero-padded), plain multiplies and adds.
///
/// # Safety
/// As [`sgemm`], for `p` oriented.
unsafe fn portable<T: Float>(p: Problem<T>) {
    let Problem {
        m,
        k,
        n,
        alpha,
        a,
        rsa,
        csa,
        b,
        rsb,
        csb,
        beta,
        c,
        rsc,
        csc,
    } = p;
    let finish = |acc: T, cp: *mut T| {
        // SAFETY: `cp` is an element of C (the caller's guarantee); read only when beta != 0.
        unsafe {
            *cp = if beta == T::zero() {
                alpha * acc
            } else {
                alpha * acc + beta * *cp
            };
        }
    };
    if k > KMAX {
        for i in 0..m as isize {
            for j in 0..n as isize {
                let mut acc = T::zero();
                for l in 0..k as isize {
                    // SAFETY: elements (i, l) of A and (l, j) of B (the caller's guarantee).
                    acc += unsafe { *a.offset(i * rsa + l * csa) * *b.offset(l * rsb + j * csb) };
                }
                // SAFETY: element (i, j) of C.
                finish(acc, unsafe { c.offset(i * rsc + j * csc) });
            }
        }
        return;
    }
    let mut panel = [T::zero(); MR_P * KMAX];
    let mut i0 = 0;
    while i0 < m {
        let mr = (m - i0).min(MR_P);
        for l in 0..k {
            for ii in 0..MR_P {
                panel[l * MR_P + ii] = if ii < mr {
                    // SAFETY: element (i0 + ii, l) of A.
                    unsafe { *a.offset((i0 + ii) as isize * rsa + l as isize * csa) }
                } else {
                    T::zero()
                };
            }
        }
        let mut j0 = 0;
        while j0 < n {
            let nr = (n - j0).min(NR);
            // SAFETY: columns j0..j0 + nr of B (the repeated last one included).
            let bj: [*const T; NR] =
                std::array::from_fn(|jj| unsafe { b.offset((j0 + jj.min(nr - 1)) as isize * csb) });
            let mut acc = [[T::zero(); MR_P]; NR];
            for l in 0..k {
                let av = &panel[l * MR_P..l * MR_P + MR_P];
                for jj in 0..NR {
                    // SAFETY: element (l, j0 + jj) of B.
                    let bv = unsafe { *bj[jj].offset(l as isize * rsb) };
                    for ii in 0..MR_P {
                        acc[jj][ii] += av[ii] * bv;
                    }
                }
            }
            for (jj, col) in acc.iter().enumerate().take(nr) {
                for (ii, &x) in col.iter().enumerate().take(mr) {
                    // SAFETY: element (i0 + ii, j0 + jj) of C.
                    finish(x, unsafe {
                        c.offset((i0 + ii) as isize * rsc + (j0 + jj) as isize * csc)
                    });
                }
            }
            j0 += NR;
        }
        i0 += MR_P;
    }
}

/// The AVX2 + FMA kernels (f32 and f64 from one macro).
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{KMAX, Problem};
    /// Vectors of rows per tile (at most).
    const NVM: usize = 2;
    /// Columns per tile.
    const NR: usize = 6;
    use std::arch::x86_64::*;
    use std::mem::MaybeUninit;

    /// One GEMM driver and its register tiles for one float type.
    macro_rules! avx2_gemm {
        ($name:ident, $t:ty, $v:ty, $lanes:expr, $loadu:ident, $maskload:ident,
         $fmadd:ident, $bcast:ident, $zero:ident, $mul:ident, $set1:ident, $storeu:ident,
         $mask:expr) => {
            /// The AVX2 + FMA GEMM (see the module doc), for `p` oriented.
            ///
            /// # Safety
            /// The CPU has AVX2 and FMA; otherwise as [`super::sgemm`].
            #[target_feature(enable = "avx2,fma")]
            pub(super) unsafe fn $name(p: Problem<$t>) {
                const L: usize = $lanes;
                const MR: usize = NVM * L;
                /// A stack panel of MR rows x KMAX, 32-byte aligned.
                #[repr(C, align(32))]
                struct Panel([MaybeUninit<$t>; MR * KMAX]);

                /// `acc` of one tile into C: rows `i0..i0 + mr`, columns `j0..j0 + nr`.
                #[target_feature(enable = "avx2,fma")]
                #[inline]
                unsafe fn store<const NV: usize>(
                    p: &Problem<$t>,
                    acc: &[[$v; NV]; NR],
                    i0: usize,
                    j0: usize,
                    mr: usize,
                    nr: usize,
                ) {
                    let (alpha, beta) = (p.alpha, p.beta);
                    let (av, bv) = ($set1(alpha), $set1(beta));
                    for jj in 0..nr {
                        // SAFETY (whole block): elements (i0 + ii, j0 + jj) of C, ii < mr
                        // (the caller's guarantee); C read only when beta != 0.
                        unsafe {
                            let cj = p.c.offset(i0 as isize * p.rsc + (j0 + jj) as isize * p.csc);
                            if p.rsc == 1 && mr == NV * L {
                                for v in 0..NV {
                                    let cp = cj.add(v * L);
                                    let x = acc[jj][v];
                                    let r = if beta == 0.0 {
                                        if alpha == 1.0 { x } else { $mul(av, x) }
                                    } else {
                                        $fmadd(av, x, $mul(bv, $loadu(cp)))
                                    };
                                    $storeu(cp, r);
                                }
                            } else {
                                let mut tmp = [0.0 as $t; NVM * L];
                                for v in 0..NV {
                                    $storeu(tmp.as_mut_ptr().add(v * L), acc[jj][v]);
                                }
                                for (ii, &x) in tmp.iter().enumerate().take(mr) {
                                    let cp = cj.offset(ii as isize * p.rsc);
                                    *cp = if beta == 0.0 {
                                        if alpha == 1.0 { x } else { alpha * x }
                                    } else {
                                        alpha.mul_add(x, beta * *cp)
                                    };
                                }
                            }
                        }
                    }
                }

                /// One tile: rows of the panel at `a` (column l at `a + l lda`, NV vectors, the
                /// lanes not in `mask` not loaded when MASKED), columns `j0..j0 + nr` of B.
                #[target_feature(enable = "avx2,fma")]
                #[inline]
                unsafe fn tile<const NV: usize, const MASKED: bool>(
                    p: &Problem<$t>,
                    a: *const $t,
                    lda: isize,
                    mask: [__m256i; NVM],
                    j0: usize,
                    nr: usize,
                ) -> [[$v; NV]; NR] {
                    let mut acc = [[$zero(); NV]; NR];
                    // SAFETY (whole block): columns j0..j0 + nr of B (the last one repeated up to
                    // NR) and the panel's columns 0..k, the masked-off lanes not touched (the
                    // caller's guarantee).
                    unsafe {
                        let bj: [*const $t; NR] = std::array::from_fn(|jj| {
                            p.b.offset((j0 + jj.min(nr - 1)) as isize * p.csb)
                        });
                        let mut a = a;
                        let mut off = 0isize;
                        for _ in 0..p.k {
                            let av: [$v; NV] = std::array::from_fn(|v| {
                                if MASKED {
                                    $maskload(a.add(v * L), mask[v])
                                } else {
                                    $loadu(a.add(v * L))
                                }
                            });
                            for jj in 0..NR {
                                let bv = $bcast(&*bj[jj].offset(off));
                                for v in 0..NV {
                                    acc[jj][v] = $fmadd(av[v], bv, acc[jj][v]);
                                }
                            }
                            a = a.offset(lda);
                            off += p.rsb;
                        }
                    }
                    acc
                }

                /// Every tile of one panel of rows `i0..i0 + mr`.
                #[target_feature(enable = "avx2,fma")]
                #[inline]
                unsafe fn panel<const NV: usize, const MASKED: bool>(
                    p: &Problem<$t>,
                    a: *const $t,
                    lda: isize,
                    i0: usize,
                    mr: usize,
                ) {
                    let mask: [__m256i; NVM] =
                        std::array::from_fn(|v| $mask(mr as i64 - (v * L) as i64));
                    let mut j0 = 0;
                    while j0 < p.n {
                        let nr = (p.n - j0).min(NR);
                        // SAFETY: the caller's guarantee, passed on.
                        unsafe {
                            let acc = tile::<NV, MASKED>(p, a, lda, mask, j0, nr);
                            store::<NV>(p, &acc, i0, j0, mr, nr);
                        }
                        j0 += NR;
                    }
                }

                let (m, k) = (p.m, p.k);
                if k == 0 || (p.rsa != 1 && k > KMAX) {
                    // The scalar loop: the same arithmetic, element by element.
                    for i in 0..m as isize {
                        for j in 0..p.n as isize {
                            let mut acc: $t = 0.0;
                            for l in 0..k as isize {
                                // SAFETY: elements (i, l) of A and (l, j) of B.
                                let (x, y) = unsafe {
                                    (
                                        *p.a.offset(i * p.rsa + l * p.csa),
                                        *p.b.offset(l * p.rsb + j * p.csb),
                                    )
                                };
                                acc = x.mul_add(y, acc);
                            }
                            // SAFETY: element (i, j) of C; read only when beta != 0.
                            unsafe {
                                let cp = p.c.offset(i * p.rsc + j * p.csc);
                                *cp = if p.beta == 0.0 {
                                    if p.alpha == 1.0 { acc } else { p.alpha * acc }
                                } else {
                                    p.alpha.mul_add(acc, p.beta * *cp)
                                };
                            }
                        }
                    }
                    return;
                }
                let mut buf = Panel([MaybeUninit::uninit(); MR * KMAX]);
                let mut i0 = 0;
                while i0 < m {
                    let mr = (m - i0).min(MR);
                    let nv = mr.div_ceil(L);
                    // SAFETY: row i0 of A (the caller's guarantee).
                    let a0 = unsafe { p.a.offset(i0 as isize * p.rsa) };
                    // SAFETY (all arms): the panel's rows are rows of A, its columns 0..k;
                    // masked loads touch only the rows that exist; the stack panel is written
                    // for every lane read (zeros past mr).
                    unsafe {
                        if p.rsa == 1 {
                            match (nv, mr == nv * L) {
                                (2, true) => panel::<2, false>(&p, a0, p.csa, i0, mr),
                                (2, false) => panel::<2, true>(&p, a0, p.csa, i0, mr),
                                (_, true) => panel::<1, false>(&p, a0, p.csa, i0, mr),
                                (_, false) => panel::<1, true>(&p, a0, p.csa, i0, mr),
                            }
                        } else {
                            let w = nv * L;
                            let dst = buf.0.as_mut_ptr();
                            for l in 0..k {
                                for ii in 0..w {
                                    let x = if ii < mr {
                                        *a0.offset(ii as isize * p.rsa + l as isize * p.csa)
                                    } else {
                                        0.0
                                    };
                                    (*dst.add(l * w + ii)).write(x);
                                }
                            }
                            let pa = buf.0.as_ptr() as *const $t;
                            match nv {
                                2 => panel::<2, false>(&p, pa, w as isize, i0, mr),
                                _ => panel::<1, false>(&p, pa, w as isize, i0, mr),
                            }
                        }
                    }
                    i0 += MR;
                }
            }
        };
    }

    /// Lanes `0..count` (clamped to 0..8) of an f32 vector, as a load mask.
    #[target_feature(enable = "avx2")]
    #[inline]
    fn mask_f32(count: i64) -> __m256i {
        let c = count.clamp(0, 8) as i32;
        _mm256_cmpgt_epi32(
            _mm256_set1_epi32(c),
            _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
        )
    }

    /// Lanes `0..count` (clamped to 0..4) of an f64 vector, as a load mask.
    #[target_feature(enable = "avx2")]
    #[inline]
    fn mask_f64(count: i64) -> __m256i {
        let c = count.clamp(0, 4);
        _mm256_cmpgt_epi64(_mm256_set1_epi64x(c), _mm256_setr_epi64x(0, 1, 2, 3))
    }

    avx2_gemm!(
        sgemm,
        f32,
        __m256,
        8,
        _mm256_loadu_ps,
        _mm256_maskload_ps,
        _mm256_fmadd_ps,
        _mm256_broadcast_ss,
        _mm256_setzero_ps,
        _mm256_mul_ps,
        _mm256_set1_ps,
        _mm256_storeu_ps,
        mask_f32
    );
    avx2_gemm!(
        dgemm,
        f64,
        __m256d,
        4,
        _mm256_loadu_pd,
        _mm256_maskload_pd,
        _mm256_fmadd_pd,
        _mm256_broadcast_sd,
        _mm256_setzero_pd,
        _mm256_mul_pd,
        _mm256_set1_pd,
        _mm256_storeu_pd,
        mask_f64
    );
}

/// The AVX-512F kernels (f32 and f64 from one macro): the same driver as [`avx2`] with
/// registers of 16 f32 (8 f64), 32 of them, and masked loads and stores for the edges.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{KMAX, Problem};
    use std::arch::x86_64::*;
    use std::mem::MaybeUninit;
    /// Vectors of rows per tile (at most).
    const NVM: usize = 2;
    /// Columns per full tile; the last tile of a panel takes 4, 8 or 12.
    const NR: usize = 12;

    /// One GEMM driver and its register tiles for one float type.
    macro_rules! avx512_gemm {
        ($name:ident, $t:ty, $v:ty, $mk:ty, $lanes:expr, $loadu:ident, $storeu:ident,
         $fmadd:ident, $zero:ident, $mul:ident, $set1:ident) => {
            /// The AVX-512F GEMM (see the module doc), for `p` oriented.
            ///
            /// # Safety
            /// The CPU has AVX-512F; otherwise as [`super::sgemm`].
            #[target_feature(enable = "avx512f,fma")]
            pub(super) unsafe fn $name(p: Problem<$t>) {
                const L: usize = $lanes;
                const MR: usize = NVM * L;
                /// A stack panel of MR rows x KMAX, 64-byte aligned.
                #[repr(C, align(64))]
                struct Panel([MaybeUninit<$t>; MR * KMAX]);

                /// The load mask of lanes `0..count` (clamped to the vector).
                #[inline(always)]
                fn mask(count: i64) -> $mk {
                    let c = count.clamp(0, L as i64) as u32;
                    (((1u32 << c) - 1) & ((1u32 << L) - 1)) as $mk
                }

                /// `acc` of one tile into C: rows `i0..i0 + mr`, columns `j0..j0 + nr`.
                #[target_feature(enable = "avx512f,fma")]
                #[inline]
                unsafe fn store<const NV: usize, const NT: usize>(
                    p: &Problem<$t>,
                    acc: &[[$v; NV]; NT],
                    masks: &[$mk; NVM],
                    i0: usize,
                    j0: usize,
                    mr: usize,
                    nr: usize,
                ) {
                    let (alpha, beta) = (p.alpha, p.beta);
                    let (av, bv) = ($set1(alpha), $set1(beta));
                    for jj in 0..nr.min(NT) {
                        // SAFETY (whole block): elements (i0 + ii, j0 + jj) of C, ii < mr
                        // (the caller's guarantee), masked lanes not touched; C read only when
                        // beta != 0.
                        unsafe {
                            let cj = p.c.offset(i0 as isize * p.rsc + (j0 + jj) as isize * p.csc);
                            if p.rsc == 1 {
                                for v in 0..NV {
                                    let cp = cj.add(v * L);
                                    let x = acc[jj][v];
                                    let r = if beta == 0.0 {
                                        if alpha == 1.0 { x } else { $mul(av, x) }
                                    } else {
                                        $fmadd(av, x, $mul(bv, $loadu(masks[v], cp)))
                                    };
                                    $storeu(cp, masks[v], r);
                                }
                            } else {
                                let mut tmp = [0.0 as $t; NVM * L];
                                for v in 0..NV {
                                    $storeu(tmp.as_mut_ptr().add(v * L), !0, acc[jj][v]);
                                }
                                for (ii, &x) in tmp.iter().enumerate().take(mr) {
                                    let cp = cj.offset(ii as isize * p.rsc);
                                    *cp = if beta == 0.0 {
                                        if alpha == 1.0 { x } else { alpha * x }
                                    } else {
                                        alpha.mul_add(x, beta * *cp)
                                    };
                                }
                            }
                        }
                    }
                }

                /// One tile: NV vectors of rows of the panel at `a` (column l at `a + l lda`,
                /// lanes outside `masks` not loaded), columns `j0..j0 + nr` of B (nr <= NT).
                #[target_feature(enable = "avx512f,fma")]
                #[inline]
                unsafe fn tile<const NV: usize, const NT: usize>(
                    p: &Problem<$t>,
                    a: *const $t,
                    lda: isize,
                    masks: &[$mk; NVM],
                    j0: usize,
                    nr: usize,
                ) -> [[$v; NV]; NT] {
                    let mut acc = [[$zero(); NV]; NT];
                    // SAFETY (whole block): columns j0..j0 + nr of B (the last one repeated up
                    // to NT) and the panel's columns 0..k, masked lanes not touched (the
                    // caller's guarantee); k > 0 (the dispatcher routes k = 0 elsewhere), which
                    // spares zeroing `acc` in memory for a loop that does not run.
                    unsafe {
                        std::hint::assert_unchecked(p.k > 0);
                        let bj: [*const $t; NT] = std::array::from_fn(|jj| {
                            p.b.offset((j0 + jj.min(nr - 1)) as isize * p.csb)
                        });
                        let mut a = a;
                        let mut off = 0isize;
                        for _ in 0..p.k {
                            let av: [$v; NV] =
                                std::array::from_fn(|v| $loadu(masks[v], a.add(v * L)));
                            for jj in 0..NT {
                                let bv = $set1(*bj[jj].offset(off));
                                for v in 0..NV {
                                    acc[jj][v] = $fmadd(av[v], bv, acc[jj][v]);
                                }
                            }
                            a = a.offset(lda);
                            off += p.rsb;
                        }
                    }
                    acc
                }

                /// Every tile of one panel of rows `i0..i0 + mr`.
                #[target_feature(enable = "avx512f,fma")]
                #[inline]
                unsafe fn panel<const NV: usize>(
                    p: &Problem<$t>,
                    a: *const $t,
                    lda: isize,
                    i0: usize,
                    mr: usize,
                ) {
                    let masks: [$mk; NVM] =
                        std::array::from_fn(|v| mask(mr as i64 - (v * L) as i64));
                    let mut j0 = 0;
                    while j0 < p.n {
                        let nr = (p.n - j0).min(NR);
                        // SAFETY: the caller's guarantee, passed on.
                        unsafe {
                            if nr > 8 {
                                let acc = tile::<NV, 12>(p, a, lda, &masks, j0, nr);
                                store::<NV, 12>(p, &acc, &masks, i0, j0, mr, nr);
                            } else if nr > 4 {
                                let acc = tile::<NV, 8>(p, a, lda, &masks, j0, nr);
                                store::<NV, 8>(p, &acc, &masks, i0, j0, mr, nr);
                            } else {
                                let acc = tile::<NV, 4>(p, a, lda, &masks, j0, nr);
                                store::<NV, 4>(p, &acc, &masks, i0, j0, mr, nr);
                            }
                        }
                        j0 += NR;
                    }
                }

                let (m, k) = (p.m, p.k);
                debug_assert!(k > 0 && (p.rsa == 1 || k <= KMAX));
                let mut buf = Panel([MaybeUninit::uninit(); MR * KMAX]);
                let mut i0 = 0;
                while i0 < m {
                    let mr = (m - i0).min(MR);
                    let nv = mr.div_ceil(L);
                    // SAFETY: row i0 of A (the caller's guarantee).
                    let a0 = unsafe { p.a.offset(i0 as isize * p.rsa) };
                    // SAFETY (all arms): the panel's rows are rows of A, its columns 0..k;
                    // masked loads touch only the rows that exist; the stack panel is written
                    // for every lane read (zeros past mr).
                    unsafe {
                        let (pa, lda) = if p.rsa == 1 {
                            (a0, p.csa)
                        } else {
                            let w = nv * L;
                            let dst = buf.0.as_mut_ptr();
                            for l in 0..k {
                                for ii in 0..w {
                                    let x = if ii < mr {
                                        *a0.offset(ii as isize * p.rsa + l as isize * p.csa)
                                    } else {
                                        0.0
                                    };
                                    (*dst.add(l * w + ii)).write(x);
                                }
                            }
                            (buf.0.as_ptr() as *const $t, w as isize)
                        };
                        if nv == 2 {
                            panel::<2>(&p, pa, lda, i0, mr);
                        } else {
                            panel::<1>(&p, pa, lda, i0, mr);
                        }
                    }
                    i0 += MR;
                }
            }
        };
    }

    avx512_gemm!(
        sgemm,
        f32,
        __m512,
        __mmask16,
        16,
        _mm512_maskz_loadu_ps,
        _mm512_mask_storeu_ps,
        _mm512_fmadd_ps,
        _mm512_setzero_ps,
        _mm512_mul_ps,
        _mm512_set1_ps
    );
    avx512_gemm!(
        dgemm,
        f64,
        __m512d,
        __mmask8,
        8,
        _mm512_maskz_loadu_pd,
        _mm512_mask_storeu_pd,
        _mm512_fmadd_pd,
        _mm512_setzero_pd,
        _mm512_mul_pd,
        _mm512_set1_pd
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::nn::kernels::tests::data;

    /// Strides of A, B and C for an m x k by k x n product, as the networks use them (and
    /// two generic ones): (name, (rsa, csa), (rsb, csb), (rsc, csc)).
    type Layout = (&'static str, (usize, usize), (usize, usize), (usize, usize));
    fn layouts(m: usize, k: usize, n: usize) -> Vec<Layout> {
        vec![
            // y = W x: row-major W, column-major batch (with a padded leading dimension), C
            // column-major in a taller buffer (the critic's stacked [hs; ha]).
            ("forward", (k, 1), (1, k + 2), (1, m + 3)),
            // dx = W^T dy: W^T is column-major.
            ("input grad", (1, m + 1), (1, k), (1, m)),
            // gw = dz x^T into the row-major weight gradient.
            ("weight grad", (1, m + 2), (n + 1, 1), (n, 1)),
            // The critic's partial product: columns of Wj, rows of the stacked buffer.
            ("partial", (1, m + 5), (1, k), (1, 2 * m + 1)),
            // Neither of C's strides 1, A strided both ways.
            ("generic", (3, 3 * m + 1), (2, 2 * k + 1), (2, 2 * m + 1)),
        ]
    }

    fn len(r: usize, c: usize, (rs, cs): (usize, usize)) -> usize {
        (r - 1) * rs + (c - 1) * cs + 1
    }

    /// One GEMM by `run` on fresh buffers; returns C (the whole buffer).
    #[allow(clippy::too_many_arguments)]
    fn product<T: Float>(
        run: &dyn Fn(Problem<T>),
        (m, k, n): (usize, usize, usize),
        l: &Layout,
        alpha: T,
        beta: T,
        a: &[T],
        b: &[T],
        c0: &[T],
    ) -> Vec<T> {
        let mut c = c0.to_vec();
        let (_, sa, sb, sc) = *l;
        run(Problem {
            m,
            k,
            n,
            alpha,
            a: a.as_ptr(),
            rsa: sa.0 as isize,
            csa: sa.1 as isize,
            b: b.as_ptr(),
            rsb: sb.0 as isize,
            csb: sb.1 as isize,
            beta,
            c: c.as_mut_ptr(),
            rsc: sc.0 as isize,
            csc: sc.1 as isize,
        });
        c
    }

    /// The GEMM engines of this CPU, each given the problem as [`sgemm`] would (oriented).
    /// A named GEMM engine.
    type Engine<T> = (&'static str, Box<dyn Fn(Problem<T>)>);

    fn engines<T: Float>() -> Vec<Engine<T>> {
        let mut e: Vec<Engine<T>> = vec![(
            "portable",
            // SAFETY: the test's buffers hold every element addressed.
            Box::new(|p: Problem<T>| unsafe { portable(p.oriented()) }),
        )];
        #[cfg(target_arch = "x86_64")]
        {
            use std::any::Any;
            fn cast<T: 'static, U: Copy + 'static>(p: Problem<T>) -> Problem<U> {
                *(&p as &dyn Any).downcast_ref::<Problem<U>>().expect("type")
            }
            let f32s = std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>();
            if has_avx2_fma() {
                e.push((
                    "avx2",
                    Box::new(move |p: Problem<T>| {
                        let p = p.oriented();
                        // SAFETY: AVX2 and FMA present; the test's buffers hold every element.
                        unsafe {
                            if f32s {
                                avx2::sgemm(cast(p))
                            } else {
                                avx2::dgemm(cast(p))
                            }
                        }
                    }),
                ));
            }
            if has_avx512() {
                e.push((
                    "avx512",
                    Box::new(move |p: Problem<T>| {
                        let p = p.oriented();
                        if p.k == 0 || (p.rsa != 1 && p.k > KMAX) {
                            return; // not this engine's problems (sgemm routes them to avx2)
                        }
                        // SAFETY: AVX-512F and FMA present; the test's buffers hold every element.
                        unsafe {
                            if f32s {
                                avx512::sgemm(cast(p))
                            } else {
                                avx512::dgemm(cast(p))
                            }
                        }
                    }),
                ));
            }
        }
        e
    }

    /// Every engine against an f64 reference, for every layout, size and (alpha, beta); beta =
    /// 0 over NaN garbage must overwrite it; the engines with fused multiply-adds agree bit for
    /// bit with each other.
    fn against_reference<T: Float>(eps: f64) {
        let sizes = [1, 3, 7, 17, 64, 65];
        let scalars = [(1.0, 0.0), (0.5, 0.0), (1.0, 1.0), (-2.0, 0.25)];
        let engines = engines::<T>();
        for &m in &sizes {
            for &k in &sizes {
                for &n in &sizes {
                    for l in layouts(m, k, n) {
                        let (name, sa, sb, sc) = l;
                        let a = data::<T>(len(m, k, sa), 1);
                        let b = data::<T>(len(k, n, sb), 2);
                        let c0 = data::<T>(len(m, n, sc), 3);
                        for &(alpha, beta) in &scalars {
                            let (al, be) = (T::of_f64(alpha), T::of_f64(beta));
                            let garbage: Vec<T> = if beta == 0.0 {
                                vec![T::of_f64(f64::NAN); c0.len()]
                            } else {
                                c0.clone()
                            };
                            let mut fused: Option<Vec<u64>> = None;
                            for (ename, run) in &engines {
                                let c = product(&**run, (m, k, n), &l, al, be, &a, &b, &garbage);
                                for i in 0..m {
                                    for j in 0..n {
                                        let (mut r, mut mag) = (0.0f64, 0.0f64);
                                        for p in 0..k {
                                            let x = a[i * sa.0 + p * sa.1].as_f64()
                                                * b[p * sb.0 + j * sb.1].as_f64();
                                            r += x;
                                            mag += x.abs();
                                        }
                                        let ci = i * sc.0 + j * sc.1;
                                        let old = c0[ci].as_f64();
                                        let want = alpha * r + beta * old;
                                        let tol = eps
                                            * (k as f64 + 2.0)
                                            * (alpha.abs() * mag + (beta * old).abs())
                                            + 1e-300;
                                        let got = c[ci].as_f64();
                                        assert!(
                                            (got - want).abs() <= tol,
                                            "{} {ename} {name} {m}x{k}x{n} alpha {alpha} beta {beta} ({i}, {j}): {got} against {want}",
                                            T::NAME
                                        );
                                    }
                                }
                                // Elements outside C's view stay as they were.
                                let mut inside = vec![false; c.len()];
                                for i in 0..m {
                                    for j in 0..n {
                                        inside[i * sc.0 + j * sc.1] = true;
                                    }
                                }
                                assert!(
                                    c.iter().zip(&garbage).zip(&inside).all(|((x, g), &ins)| {
                                        ins || x.as_f64().to_bits() == g.as_f64().to_bits()
                                    }),
                                    "{ename} {name}: wrote outside C"
                                );
                                if *ename != "portable" {
                                    let bits: Vec<u64> =
                                        c.iter().map(|x| x.as_f64().to_bits()).collect();
                                    if let Some(f) = &fused {
                                        assert!(
                                            f == &bits,
                                            "{} {ename} {name} {m}x{k}x{n}: other bits than avx2",
                                            T::NAME
                                        );
                                    } else {
                                        fused = Some(bits);
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn gemm_f32_matches_an_f64_reference_in_every_layout() {
        against_reference::<f32>(f64::from(f32::EPSILON));
    }

    #[test]
    fn gemm_f64_matches_an_f64_reference_in_every_layout() {
        against_reference::<f64>(f64::EPSILON);
    }

    /// The product of some columns (or rows) of C alone gives the bits the whole product gives
    /// there: the property the split kernels' thread-count invariance rests on.
    fn sub_blocks<T: Float>() {
        for (m, k, n) in [
            (64, 64, 256),
            (23, 256, 64),
            (65, 17, 131),
            (4, 64, 37),
            (1, 64, 256),
        ] {
            for l in layouts(m, k, n) {
                let (name, sa, sb, sc) = l;
                let a = data::<T>(len(m, k, sa), 4);
                let b = data::<T>(len(k, n, sb), 5);
                let c0 = data::<T>(len(m, n, sc), 6);
                for (ename, run) in engines::<T>() {
                    for (alpha, beta) in [(T::one(), T::zero()), (T::of_f64(0.5), T::of_f64(-1.5))]
                    {
                        let whole = product(&*run, (m, k, n), &l, alpha, beta, &a, &b, &c0);
                        // Columns 0..j1, j1..j2, j2..n, and rows 0..i1, i1..m, each on its own.
                        let mut parts = c0.clone();
                        let (j1, j2) = (n / 3, n.div_ceil(2));
                        for r in [0..j1, j1..j2.min(n), j2.min(n)..n] {
                            if r.is_empty() {
                                continue;
                            }
                            let sub = Problem {
                                m,
                                k,
                                n: r.len(),
                                alpha,
                                a: a.as_ptr(),
                                rsa: sa.0 as isize,
                                csa: sa.1 as isize,
                                // SAFETY: column r.start of B and C, inside the buffers.
                                b: unsafe { b.as_ptr().add(r.start * sb.1) },
                                rsb: sb.0 as isize,
                                csb: sb.1 as isize,
                                beta,
                                c: unsafe { parts.as_mut_ptr().add(r.start * sc.1) },
                                rsc: sc.0 as isize,
                                csc: sc.1 as isize,
                            };
                            run(sub);
                        }
                        let bits =
                            |v: &[T]| v.iter().map(|x| x.as_f64().to_bits()).collect::<Vec<_>>();
                        assert_eq!(
                            bits(&whole),
                            bits(&parts),
                            "{} {ename} {name} {m}x{k}x{n}: columns",
                            T::NAME
                        );
                        let mut parts = c0.clone();
                        let i1 = m / 2 + m % 3;
                        for r in [0..i1.min(m), i1.min(m)..m] {
                            if r.is_empty() {
                                continue;
                            }
                            let sub = Problem {
                                m: r.len(),
                                k,
                                n,
                                alpha,
                                // SAFETY: row r.start of A and C, inside the buffers.
                                a: unsafe { a.as_ptr().add(r.start * sa.0) },
                                rsa: sa.0 as isize,
                                csa: sa.1 as isize,
                                b: b.as_ptr(),
                                rsb: sb.0 as isize,
                                csb: sb.1 as isize,
                                beta,
                                c: unsafe { parts.as_mut_ptr().add(r.start * sc.0) },
                                rsc: sc.0 as isize,
                                csc: sc.1 as isize,
                            };
                            run(sub);
                        }
                        assert_eq!(
                            bits(&whole),
                            bits(&parts),
                            "{} {ename} {name} {m}x{k}x{n}: rows",
                            T::NAME
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn column_and_row_blocks_give_the_bits_of_the_whole() {
        sub_blocks::<f32>();
        sub_blocks::<f64>();
    }

    /// A long k with a strided A takes the scalar loop (no stack panel): same bits as the
    /// tiles would give, close to the reference.
    #[test]
    fn long_k_with_strided_a() {
        let (m, k, n) = (5, KMAX + 88, 9);
        let l: Layout = ("forward", (k, 1), (1, k), (1, m));
        let a = data::<f32>(m * k, 7);
        let b = data::<f32>(k * n, 8);
        let c0 = vec![f32::NAN; m * n];
        let mut first: Option<Vec<u32>> = None;
        for (ename, run) in engines::<f32>() {
            if ename == "avx512" {
                continue; // sgemm does not route these to it
            }
            let c = product(&*run, (m, k, n), &l, 1.0, 0.0, &a, &b, &c0);
            for i in 0..m {
                for j in 0..n {
                    let r: f64 = (0..k)
                        .map(|p| f64::from(a[i * k + p]) * f64::from(b[p + j * k]))
                        .sum();
                    assert!(
                        (f64::from(c[i + j * m]) - r).abs() < 1e-4,
                        "{ename} ({i}, {j})"
                    );
                }
            }
            if ename != "portable" {
                first = Some(c.iter().map(|x| x.to_bits()).collect());
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = first;
        #[cfg(target_arch = "x86_64")]
        if let Some(f) = first {
            // The tiles on the same problem with A given column-major (read in place).
            let at: Vec<f32> = (0..m * k).map(|x| a[(x % m) * k + x / m]).collect();
            let mut c = c0.clone();
            // SAFETY: the buffers hold every element addressed.
            unsafe {
                sgemm(
                    m,
                    k,
                    n,
                    1.0,
                    at.as_ptr(),
                    1,
                    m as isize,
                    b.as_ptr(),
                    1,
                    k as isize,
                    0.0,
                    c.as_mut_ptr(),
                    1,
                    m as isize,
                )
            };
            assert_eq!(f, c.iter().map(|x| x.to_bits()).collect::<Vec<_>>());
        }
    }
}
