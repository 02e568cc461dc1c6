//! Internal building blocks of the networks: strided matrix views over slices, one checked GEMM
//! wrapper, the dense layer's forward and backward passes, and the element-wise loops (bias and
//! activation, activation derivative and bias gradient, Adam, soft update).
//!
//! Layouts: parameters are flat vectors with each weight matrix row-major `[out][in]` (PyTorch's
//! order, which is also the order on disk); batches are column-major with one sample per
//! column. matrixmultiply takes any strides, so no transposed copy is ever made.

use crate::nn::Activation;
use crate::nn::float::Float;
#[cfg(target_arch = "x86_64")]
use crate::nn::float::has_avx2;

/// True when a `rows` x `cols` view with strides (`rs`, `cs`) fits in `len` elements.
fn fits(len: usize, rows: usize, cols: usize, rs: usize, cs: usize) -> bool {
    rows == 0 || cols == 0 || (rows - 1) * rs + (cols - 1) * cs < len
}

/// A read-only strided matrix view: element (i, j) is `data[i * rs + j * cs]`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Mat<'a, T> {
    data: &'a [T],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl<'a, T> Mat<'a, T> {
    /// A view; panics if it does not fit in `data`.
    pub fn new(data: &'a [T], rows: usize, cols: usize, rs: usize, cs: usize) -> Self {
        assert!(
            fits(data.len(), rows, cols, rs, cs),
            "matrix view out of bounds"
        );
        Mat {
            data,
            rows,
            cols,
            rs,
            cs,
        }
    }
    /// Column-major, leading dimension `rows`.
    pub fn col_major(data: &'a [T], rows: usize, cols: usize) -> Self {
        Self::new(data, rows, cols, 1, rows)
    }
    /// Row-major, leading dimension `cols`.
    pub fn row_major(data: &'a [T], rows: usize, cols: usize) -> Self {
        Self::new(data, rows, cols, cols, 1)
    }
    /// The transpose (a view, no copy).
    pub fn t(self) -> Self {
        Mat {
            data: self.data,
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
        }
    }
    /// Column `j` as a slice (needs a unit row stride).
    pub fn col(&self, j: usize) -> &'a [T] {
        debug_assert_eq!(self.rs, 1);
        &self.data[j * self.cs..j * self.cs + self.rows]
    }
}

/// A mutable strided matrix view.
#[derive(Debug)]
pub(crate) struct MatMut<'a, T> {
    data: &'a mut [T],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl<'a, T> MatMut<'a, T> {
    /// A view; panics if it does not fit in `data`.
    pub fn new(data: &'a mut [T], rows: usize, cols: usize, rs: usize, cs: usize) -> Self {
        assert!(
            fits(data.len(), rows, cols, rs, cs),
            "matrix view out of bounds"
        );
        MatMut {
            data,
            rows,
            cols,
            rs,
            cs,
        }
    }
    /// Column-major, leading dimension `rows`.
    pub fn col_major(data: &'a mut [T], rows: usize, cols: usize) -> Self {
        Self::new(data, rows, cols, 1, rows)
    }
    /// Row-major, leading dimension `cols`.
    pub fn row_major(data: &'a mut [T], rows: usize, cols: usize) -> Self {
        Self::new(data, rows, cols, cols, 1)
    }
    /// A shorter-lived mutable view of the same matrix.
    pub fn rb(&mut self) -> MatMut<'_, T> {
        MatMut {
            data: self.data,
            rows: self.rows,
            cols: self.cols,
            rs: self.rs,
            cs: self.cs,
        }
    }
    /// A read-only view of the same matrix.
    pub fn as_mat(&self) -> Mat<'_, T> {
        Mat {
            data: self.data,
            rows: self.rows,
            cols: self.cols,
            rs: self.rs,
            cs: self.cs,
        }
    }
    /// Column `j` as a mutable slice (needs a unit row stride).
    pub fn col_mut(&mut self, j: usize) -> &mut [T] {
        debug_assert_eq!(self.rs, 1);
        &mut self.data[j * self.cs..j * self.cs + self.rows]
    }
}

/// `c <- alpha a b + beta c`. Panics on mismatched shapes.
pub(crate) fn gemm<T: Float>(alpha: T, a: Mat<'_, T>, b: Mat<'_, T>, beta: T, c: MatMut<'_, T>) {
    assert!(
        a.cols == b.rows && c.rows == a.rows && c.cols == b.cols,
        "gemm: {}x{} times {}x{} into {}x{}",
        a.rows,
        a.cols,
        b.rows,
        b.cols,
        c.rows,
        c.cols
    );
    if c.rows == 0 || c.cols == 0 {
        return;
    }
    // SAFETY: the three views were bounds-checked when made, and `c` is a unique borrow, so it
    // cannot overlap `a` or `b`.
    unsafe {
        T::gemm_raw(
            a.rows,
            a.cols,
            b.cols,
            alpha,
            a.data.as_ptr(),
            a.rs as isize,
            a.cs as isize,
            b.data.as_ptr(),
            b.rs as isize,
            b.cs as isize,
            beta,
            c.data.as_mut_ptr(),
            c.rs as isize,
            c.cs as isize,
        )
    }
}

/// Where one dense layer lives in a flat parameter vector: the row-major `[out][in]` weight at
/// `w`, then the bias at `b`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct DenseSlot {
    pub w: usize,
    pub b: usize,
    pub inp: usize,
    pub out: usize,
}

impl DenseSlot {
    /// A slot at `offset` (weight first, bias right after).
    pub fn at(offset: usize, inp: usize, out: usize) -> Self {
        DenseSlot {
            w: offset,
            b: offset + out * inp,
            inp,
            out,
        }
    }
    /// Number of parameters (weight plus bias).
    pub fn len(&self) -> usize {
        self.out * self.inp + self.out
    }
    /// One past the last parameter.
    pub fn end(&self) -> usize {
        self.w + self.len()
    }
    /// The weight as a matrix view.
    pub fn weight<'a, T>(&self, p: &'a [T]) -> Mat<'a, T> {
        Mat::row_major(&p[self.w..self.b], self.out, self.inp)
    }
    /// The bias.
    pub fn bias<'a, T>(&self, p: &'a [T]) -> &'a [T] {
        &p[self.b..self.b + self.out]
    }
}

/// One dense layer `y = act(W x + b)`: the flat parameter vector it lives in, where, and its
/// activation.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Dense<'a, T> {
    pub p: &'a [T],
    pub s: DenseSlot,
    pub act: Activation,
}

impl<'a, T> Dense<'a, T> {
    /// The layer at slot `s` of `p` with activation `act`.
    pub fn new(p: &'a [T], s: DenseSlot, act: Activation) -> Self {
        Dense { p, s, act }
    }
}

/// `y <- act(W x + b)` for a batch `x` (in x n) into `y` (out x n, unit row stride).
pub(crate) fn dense_forward<T: Float>(layer: Dense<'_, T>, x: Mat<'_, T>, mut y: MatMut<'_, T>) {
    let Dense { p, s, act } = layer;
    gemm(T::one(), s.weight(p), x, T::zero(), y.rb());
    let b = s.bias(p);
    let contiguous = y.rs == 1 && y.cs == y.rows;
    for j in 0..y.cols {
        let col = y.col_mut(j);
        for (z, bi) in col.iter_mut().zip(b) {
            *z += *bi;
        }
        if !contiguous {
            activate(col, act);
        }
    }
    if contiguous {
        // One call over the whole batch: the vector loop runs without per-column overhead.
        let len = y.rows * y.cols;
        activate(&mut y.data[..len], act);
    }
}

/// `x <- act(x)` element-wise.
pub(crate) fn activate<T: Float>(xs: &mut [T], act: Activation) {
    match act {
        Activation::Tanh => T::tanh_in_place(xs),
        Activation::Relu => {
            for z in xs.iter_mut() {
                // `max` would turn NaN into 0; keep it visible.
                if *z < T::zero() {
                    *z = T::zero();
                }
            }
        }
        Activation::Identity => {}
    }
}

/// Backward through one dense layer.
///
/// On entry `dy` holds dL/dy for the layer's output `y`; on exit it holds dL/dz (z the
/// pre-activation). If `grad` is given (same layout as the parameters), the layer's weight and
/// bias gradients are written (overwritten) there; if `dx` is given, dL/dx is written to it.
pub(crate) fn dense_backward<T: Float>(
    layer: Dense<'_, T>,
    x: Mat<'_, T>,
    y: Mat<'_, T>,
    mut dy: MatMut<'_, T>,
    grad: Option<&mut [T]>,
    dx: Option<MatMut<'_, T>>,
) {
    let Dense { p, s, act } = layer;
    let n = dy.cols;
    if dy.rs == 1 && dy.cs == dy.rows && y.rs == 1 && y.cs == y.rows {
        // Both contiguous: one loop over the whole batch.
        let len = dy.rows * n;
        act_derivative(&mut dy.data[..len], &y.data[..len], act);
    } else {
        for j in 0..n {
            act_derivative(dy.col_mut(j), y.col(j), act);
        }
    }
    if let Some(grad) = grad {
        let (gw, gb) = grad[s.w..s.end()].split_at_mut(s.out * s.inp);
        gemm(
            T::one(),
            dy.as_mat(),
            x.t(),
            T::zero(),
            MatMut::row_major(gw, s.out, s.inp),
        );
        gb.fill(T::zero());
        for j in 0..n {
            for (b, d) in gb.iter_mut().zip(dy.as_mat().col(j)) {
                *b += *d;
            }
        }
    }
    if let Some(dx) = dx {
        gemm(T::one(), s.weight(p).t(), dy.as_mat(), T::zero(), dx);
    }
}

/// `g <- g * act'(z)`, the derivative written in terms of the output `y = act(z)`.
#[inline]
pub(crate) fn act_derivative<T: Float>(g: &mut [T], y: &[T], act: Activation) {
    match act {
        Activation::Tanh => {
            for (gi, yi) in g.iter_mut().zip(y) {
                *gi *= T::one() - *yi * *yi;
            }
        }
        Activation::Relu => {
            for (gi, yi) in g.iter_mut().zip(y) {
                if *yi <= T::zero() {
                    *gi = T::zero();
                }
            }
        }
        Activation::Identity => {}
    }
}

/// Adam constants for one step, already bias-corrected.
#[derive(Clone, Copy, Debug)]
pub(crate) struct AdamStep<T> {
    pub one_minus_beta1: T,
    pub beta2: T,
    pub one_minus_beta2: T,
    pub step_size: T,
    pub inv_bc2_sqrt: T,
    pub eps: T,
    pub weight_decay: T,
}

#[inline(always)]
fn adam_loop<T: Float>(p: &mut [T], g: &[T], m: &mut [T], v: &mut [T], c: AdamStep<T>) {
    let n = p.len();
    let (g, m, v) = (&g[..n], &mut m[..n], &mut v[..n]);
    for i in 0..n {
        let gi = g[i] + c.weight_decay * p[i];
        // torch: exp_avg.lerp_(grad, 1 - beta1); exp_avg_sq.mul_(beta2).addcmul_(g, g, 1 - beta2)
        let mi = m[i] + c.one_minus_beta1 * (gi - m[i]);
        let vi = v[i] * c.beta2 + c.one_minus_beta2 * gi * gi;
        m[i] = mi;
        v[i] = vi;
        let denom = vi.sqrt() * c.inv_bc2_sqrt + c.eps;
        p[i] -= c.step_size * (mi / denom);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn adam_loop_avx2<T: Float>(p: &mut [T], g: &[T], m: &mut [T], v: &mut [T], c: AdamStep<T>) {
    adam_loop(p, g, m, v, c)
}

/// One Adam update of `p` in place (slices of equal length).
pub(crate) fn adam_update<T: Float>(
    p: &mut [T],
    g: &[T],
    m: &mut [T],
    v: &mut [T],
    c: AdamStep<T>,
) {
    assert!(g.len() == p.len() && m.len() == p.len() && v.len() == p.len());
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: the CPU supports AVX2 (checked above).
        unsafe { adam_loop_avx2(p, g, m, v, c) };
        return;
    }
    adam_loop(p, g, m, v, c)
}

/// `t <- tau o + (1 - tau) t` element-wise.
pub(crate) fn soft_update<T: Float>(t: &mut [T], o: &[T], tau: T) {
    assert_eq!(t.len(), o.len(), "soft update between different layouts");
    let keep = T::one() - tau;
    for (ti, oi) in t.iter_mut().zip(o) {
        *ti = tau * *oi + keep * *ti;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gemm_handles_transposed_and_strided_views() {
        // a: 2x3 row-major, b: 3x2 given as the transpose of a 2x3 row-major.
        let a = [1.0f64, 2.0, 3.0, 4.0, 5.0, 6.0];
        let bt = [1.0f64, 0.0, -1.0, 2.0, 1.0, 0.0];
        let mut c = [0.0f64; 8]; // 2x2 with column stride 4 (rows 0..2 of a 4 x 2 buffer)
        gemm(
            1.0,
            Mat::row_major(&a, 2, 3),
            Mat::row_major(&bt, 2, 3).t(),
            0.0,
            MatMut::new(&mut c, 2, 2, 1, 4),
        );
        // a b = [[1-3, 2+2], [4-6, 8+5]]
        assert_eq!([c[0], c[1], c[4], c[5]], [-2.0, -2.0, 4.0, 13.0]);
        assert_eq!([c[2], c[3], c[6], c[7]], [0.0; 4]);
    }

    #[test]
    #[should_panic(expected = "out of bounds")]
    fn views_are_bounds_checked() {
        let a = [0.0f32; 5];
        let _ = Mat::col_major(&a, 2, 3);
    }
}
