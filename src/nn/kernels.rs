//! Internal building blocks of the networks: strided matrix views over slices, one checked GEMM
//! wrapper (over [`crate::nn::gemm`]), the dense layer's forward and backward passes, and the
//! element-wise loops (bias and activation, activation derivative and bias gradient, Adam, soft
//! update).
//!
//! Layouts: parameters are flat vectors with each weight matrix row-major `[out][in]` (PyTorch's
//! order, which is also the order on disk); batches are column-major with one sample per
//! column. The GEMM takes any strides, so no transposed copy of a batch is ever made.
//!
//! Every kernel here splits its work over the process's thread pool ([`crate::nn::pool`]) when
//! the batch is large enough: GEMMs, the forward pass and the input gradient by batch columns,
//! the weight gradients by output rows (or input columns), element-wise loops by ranges. Each
//! output element is computed by the same instructions in the same order whatever the split
//! (the GEMM sums every element over k in order, in one accumulator, wherever its tile lies),
//! so the results are bit-identical for every thread count.
//!
//! The training update does not use these splitting entry points: it runs coarse pool jobs
//! (`rl::ac`, through `Mlp::forward_cols` and the like) whose parts call the `_serial` kernels
//! here on their own batch columns ([`col_block`]) or parameter rows ([`grad_step_rows`]).
//! There the weight gradients are summed by batch columns, each part over its own columns into
//! its own buffer ([`GradParts`]), and the shares added in part order: the same bits for a
//! given thread count (with one part, those of the splitting entry points), but not the same
//! bits for every count.

use crate::nn::Activation;
use crate::nn::adam::Adam;
use crate::nn::float::Float;
#[cfg(target_arch = "x86_64")]
use crate::nn::float::has_avx2;
use crate::nn::pool::{self, SendPtr};
use std::ops::Range;

/// Fewest batch columns (or rows) a part of a split kernel gets: below, it runs on one thread.
const MIN_PART: usize = 32;
/// Fewest elements a part of a split element-wise loop gets.
const MIN_ELEMS: usize = 4096;

/// True when a `rows` x `cols` view with strides (`rs`, `cs`) fits in `len` elements.
fn fits(len: usize, rows: usize, cols: usize, rs: usize, cs: usize) -> bool {
    rows == 0 || cols == 0 || (rows - 1) * rs + (cols - 1) * cs < len
}

/// A read-only strided matrix view: element (i, j) is `data[i * rs + j * cs]`.
#[derive(Debug)]
pub(crate) struct Mat<'a, T> {
    data: &'a [T],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl<T> Clone for Mat<'_, T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Mat<'_, T> {}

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
    /// Columns `r` (a view of the same elements).
    pub fn cols(&self, r: Range<usize>) -> Self {
        let cols = r.len();
        if cols == 0 || self.rows == 0 {
            return Mat { cols, ..*self };
        }
        let len = (self.rows - 1) * self.rs + (cols - 1) * self.cs + 1;
        Mat {
            data: &self.data[r.start * self.cs..r.start * self.cs + len],
            cols,
            ..*self
        }
    }
    /// Rows `r` (a view of the same elements).
    pub fn rows(&self, r: Range<usize>) -> Self {
        self.t().cols(r).t()
    }
}

/// A mutable matrix that the parts of one pool job each take disjoint blocks of.
#[derive(Debug)]
struct Shared<T> {
    ptr: SendPtr<T>,
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl<T> Clone for Shared<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Shared<T> {}

impl<T> Shared<T> {
    /// Split `m` into blocks; `None` if its columns (`by_cols`) or rows could overlap in memory.
    fn of(m: &mut MatMut<'_, T>, by_cols: bool) -> Option<Self> {
        let disjoint = if by_cols {
            m.rows == 0 || (m.rows - 1) * m.rs < m.cs
        } else {
            m.cols == 0 || (m.cols - 1) * m.cs < m.rs
        };
        disjoint.then_some(Shared {
            ptr: SendPtr(m.data.as_mut_ptr()),
            rows: m.rows,
            cols: m.cols,
            rs: m.rs,
            cs: m.cs,
        })
    }

    /// Columns `r` as a mutable view.
    ///
    /// # Safety
    /// The blocks taken at the same time must not overlap (distinct column ranges of a matrix
    /// accepted by [`Shared::of`] with `by_cols`), and the matrix must outlive the view.
    unsafe fn cols<'b>(&self, r: Range<usize>) -> MatMut<'b, T> {
        let cols = r.len();
        let (start, len) = if cols == 0 || self.rows == 0 {
            (0, 0)
        } else {
            (
                r.start * self.cs,
                (self.rows - 1) * self.rs + (cols - 1) * self.cs + 1,
            )
        };
        MatMut {
            // SAFETY: inside the original view's slice (`r` within its columns); exclusive by
            // the caller's guarantee.
            data: unsafe { std::slice::from_raw_parts_mut(self.ptr.0.add(start), len) },
            rows: self.rows,
            cols,
            rs: self.rs,
            cs: self.cs,
        }
    }

    /// Rows `r` as a mutable view.
    ///
    /// # Safety
    /// As [`Shared::cols`], for distinct row ranges of a matrix accepted with `by_cols` false.
    unsafe fn rows<'b>(&self, r: Range<usize>) -> MatMut<'b, T> {
        let t = Shared {
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
            ..*self
        };
        // SAFETY: the transpose's columns are our rows; the caller's guarantee carries over.
        let m = unsafe { t.cols(r) };
        MatMut {
            rows: m.cols,
            cols: m.rows,
            rs: m.cs,
            cs: m.rs,
            data: m.data,
        }
    }
}

/// A mutable slice whose disjoint ranges the parts of one pool job each take.
#[derive(Debug)]
struct SharedSlice<T> {
    ptr: SendPtr<T>,
    len: usize,
}

impl<T> Clone for SharedSlice<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for SharedSlice<T> {}

impl<T> SharedSlice<T> {
    fn of(x: &mut [T]) -> Self {
        SharedSlice {
            ptr: SendPtr(x.as_mut_ptr()),
            len: x.len(),
        }
    }
    /// Elements `r`.
    ///
    /// # Safety
    /// Ranges taken at the same time must not overlap; the slice must outlive the result.
    unsafe fn range<'b>(&self, r: Range<usize>) -> &'b mut [T] {
        assert!(r.end <= self.len);
        // SAFETY: in bounds (checked); exclusive by the caller's guarantee.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.0.add(r.start), r.len()) }
    }
}

/// Columns `r` of a column-major buffer with `ld` rows (leading dimension) behind `ptr`, as one
/// contiguous mutable slice of `r.len() * ld` elements.
///
/// # Safety
/// `ptr` must point to a live buffer of at least `r.end * ld` elements; the blocks taken at the
/// same time must not overlap, and no reference to the same elements may be live meanwhile.
pub(crate) unsafe fn col_block<'b, T>(ptr: SendPtr<T>, ld: usize, r: Range<usize>) -> &'b mut [T] {
    // SAFETY: in bounds and exclusive by the caller's guarantee.
    unsafe { std::slice::from_raw_parts_mut(ptr.0.add(r.start * ld), r.len() * ld) }
}

/// Elements `r` of the buffer behind `ptr`.
///
/// # Safety
/// As [`col_block`]: in bounds, and not overlapping any other live view.
pub(crate) unsafe fn range_of<'b, T>(ptr: SendPtr<T>, r: Range<usize>) -> &'b mut [T] {
    // SAFETY: in bounds and exclusive by the caller's guarantee.
    unsafe { std::slice::from_raw_parts_mut(ptr.0.add(r.start), r.len()) }
}

/// The weight and bias gradients of output rows `rows` of one dense layer on this thread:
/// `gw[rows] <- dz[rows] x^T`, `gb[rows] <- sum_j dz[rows, j]` (each element summed over the
/// whole batch in order, as [`dense_backward`] computes it). `gw` holds those rows of the
/// row-major weight gradient, `gb` those entries of the bias gradient.
pub(crate) fn weight_grad_rows<T: Float>(
    s: DenseSlot,
    x: Mat<'_, T>,
    dz: Mat<'_, T>,
    rows: Range<usize>,
    gw: &mut [T],
    gb: &mut [T],
) {
    let m = rows.len();
    if m == 0 {
        return;
    }
    let dzr = dz.rows(rows);
    gemm_serial(
        T::one(),
        dzr,
        x.t(),
        T::zero(),
        MatMut::row_major(&mut gw[..m * s.inp], m, s.inp),
    );
    bias_grad(&mut gb[..m], dzr);
}

/// How many parts a pool job over a batch of `n` columns has: the pool's threads, but at least
/// [`MIN_PART`] columns a part (1: the job runs on the caller alone).
pub(crate) fn parts_for(n: usize) -> usize {
    pool::global().threads().min(n / MIN_PART).max(1)
}

/// `f(columns)` for each part of a batch of `n` columns (see [`parts_for`]), in parallel.
pub(crate) fn split_batch(n: usize, f: &(dyn Fn(Range<usize>) + Sync)) {
    let parts = parts_for(n);
    run_parts(parts, &|part| f(pool::part_range(n, parts, part)));
}

/// `f(part)` for every part in `0..parts`, in parallel. Parts beyond the pool's threads (the
/// pool was resized since `parts` was chosen, or a test asks for more) all run here, in order.
pub(crate) fn run_parts(parts: usize, f: &(dyn Fn(usize) + Sync)) {
    let pool = pool::global();
    if parts <= 1 {
        f(0);
    } else if parts > pool.threads() {
        (0..parts).for_each(f);
    } else {
        pool.run(&|part| {
            if part < parts {
                f(part)
            }
        });
    }
}

/// A network's parameters, gradient and Adam moments (four buffers of one layout), for the
/// parts of one pool job that each update their own ranges.
#[derive(Debug)]
pub(crate) struct ParamBufs<T> {
    p: SendPtr<T>,
    g: SendPtr<T>,
    m: SendPtr<T>,
    v: SendPtr<T>,
}

impl<T> ParamBufs<T> {
    /// The four buffers (of equal length; panics otherwise), borrowed for as long as the
    /// result is used.
    pub fn new(p: &mut [T], g: &mut [T], m: &mut [T], v: &mut [T]) -> Self {
        let len = p.len();
        assert!(
            g.len() == len && m.len() == len && v.len() == len,
            "parameter buffers of different lengths"
        );
        ParamBufs {
            p: SendPtr(p.as_mut_ptr()),
            g: SendPtr(g.as_mut_ptr()),
            m: SendPtr(m.as_mut_ptr()),
            v: SendPtr(v.as_mut_ptr()),
        }
    }
}

/// The gradient buffers of the parts of a pool job that splits a batch by columns: each part
/// writes the weight and bias gradients of its own columns (its share of the sum over the
/// batch) into its own buffer, where it stays in that core's cache; [`grad_step_rows`] then
/// sums the shares. Part 0's buffer is the network's gradient buffer itself, the others are
/// held here (sized on first use, so a training step allocates nothing).
#[derive(Clone, Debug, Default)]
pub(crate) struct GradParts<T> {
    rest: Vec<Vec<T>>,
    ptrs: Vec<SendPtr<T>>,
}

impl<T: Float> GradParts<T> {
    /// No buffers yet.
    pub fn new() -> Self {
        GradParts {
            rest: Vec::new(),
            ptrs: Vec::new(),
        }
    }

    /// The buffers of `parts` parts, part 0's being `grad`.
    pub fn point<'a>(&'a mut self, grad: &'a mut [T], parts: usize) -> PartGrads<'a, T> {
        let (len, parts) = (grad.len(), parts.max(1));
        if self.rest.len() < parts - 1 || self.rest.iter().any(|b| b.len() != len) {
            self.rest = (1..parts).map(|_| vec![T::zero(); len]).collect();
        }
        self.ptrs.clear();
        self.ptrs.push(SendPtr(grad.as_mut_ptr()));
        for b in &mut self.rest[..parts - 1] {
            self.ptrs.push(SendPtr(b.as_mut_ptr()));
        }
        PartGrads {
            ptrs: &self.ptrs,
            len,
            _grad: std::marker::PhantomData,
        }
    }
}

/// The per-part gradient buffers of one update (see [`GradParts::point`]), each as long as the
/// network's parameters.
#[derive(Debug)]
pub(crate) struct PartGrads<'a, T> {
    ptrs: &'a [SendPtr<T>],
    len: usize,
    _grad: std::marker::PhantomData<&'a mut [T]>,
}

impl<'a, T: Float> PartGrads<'a, T> {
    /// Number of parts.
    pub fn parts(&self) -> usize {
        self.ptrs.len()
    }

    /// Part `part`'s whole buffer.
    ///
    /// # Safety
    /// Only one part uses a buffer at a time, and no other view of it is live meanwhile.
    pub unsafe fn part(&self, part: usize) -> &'a mut [T] {
        // SAFETY: each buffer is `len` long and exclusive by the caller's guarantee.
        unsafe { range_of(self.ptrs[part], 0..self.len) }
    }
}

/// After every part of a column job wrote its share into `grads`: sums the shares into part
/// 0's buffer (the network's gradient) and takes Adam step `opt` on the parameters `p`, in one
/// pool job split by each layer's output rows (`slots` cover the parameters). Every element is
/// summed part by part in order, `((g0 + g1) + g2) + ...`, so one thread count always gives the
/// same bits; with one part the gradient is the whole batch's sum, as [`dense_backward`] has it.
pub(crate) fn grad_step_rows<T: Float>(
    slots: &[DenseSlot],
    p: &mut [T],
    grads: &PartGrads<'_, T>,
    opt: &mut Adam<T>,
) {
    assert!(
        grads.len == p.len()
            && slots.iter().map(DenseSlot::len).sum::<usize>() == p.len()
            && slots.iter().all(|s| s.end() <= p.len()),
        "grad_step: gradient buffers or layers differ from the parameters"
    );
    let c = opt.begin_step();
    let (m, v) = opt.moments_mut();
    // SAFETY: part 0's buffer is used only through `bufs` from here on.
    let bufs = ParamBufs::new(p, unsafe { grads.part(0) }, m, v);
    let parts = grads.parts();
    run_parts(parts, &|part| {
        for_rows_of(slots, parts, part, &mut |r| {
            // SAFETY: each part takes its own rows of every layer; the other parts' buffers
            // are only read.
            let (p, g, m, v) = unsafe {
                (
                    range_of(bufs.p, r.clone()),
                    range_of(bufs.g, r.clone()),
                    range_of(bufs.m, r.clone()),
                    range_of(bufs.v, r.clone()),
                )
            };
            for q in 1..parts {
                // SAFETY: as above.
                let share = unsafe { range_of(grads.ptrs[q], r.clone()) };
                for (a, b) in g.iter_mut().zip(share.iter()) {
                    *a += *b;
                }
            }
            adam_serial(p, g, m, v, c);
        });
    });
}

/// `f(range)` for the parameter ranges that part `part` of `parts` owns in a job split by each
/// layer's output rows: of every slot, the weight rows `part_range(out, parts, part)`, then
/// those bias entries. The parts' ranges are disjoint and cover the slots.
pub(crate) fn for_rows_of(
    slots: &[DenseSlot],
    parts: usize,
    part: usize,
    f: &mut dyn FnMut(Range<usize>),
) {
    for s in slots {
        let rows = pool::part_range(s.out, parts, part);
        if rows.is_empty() {
            continue;
        }
        f(s.w + rows.start * s.inp..s.w + rows.end * s.inp);
        f(s.b + rows.start..s.b + rows.end);
    }
}

/// `f` on each part of `0..n` in parallel (one range when `n` is small).
fn split(n: usize, min_per_part: usize, f: &(dyn Fn(Range<usize>) + Sync)) {
    pool::global().split(n, min_per_part, f)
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

/// `c <- alpha a b + beta c`, split over the pool by the longer of c's two sides. Panics on
/// mismatched shapes.
pub(crate) fn gemm<T: Float>(
    alpha: T,
    a: Mat<'_, T>,
    b: Mat<'_, T>,
    beta: T,
    mut c: MatMut<'_, T>,
) {
    let by_cols = c.cols >= c.rows;
    let n = if by_cols { c.cols } else { c.rows };
    match Shared::of(&mut c, by_cols) {
        Some(sc) if n >= 2 * MIN_PART && pool::global().threads() > 1 => split(n, MIN_PART, &|r| {
            // SAFETY: the parts' ranges are disjoint; `c` is borrowed for the whole job.
            if by_cols {
                gemm_serial(alpha, a, b.cols(r.clone()), beta, unsafe { sc.cols(r) });
            } else {
                gemm_serial(alpha, a.rows(r.clone()), b, beta, unsafe { sc.rows(r) });
            }
        }),
        _ => gemm_serial(alpha, a, b, beta, c),
    }
}

/// `c <- alpha a b + beta c` on this thread. Panics on mismatched shapes.
pub(crate) fn gemm_serial<T: Float>(
    alpha: T,
    a: Mat<'_, T>,
    b: Mat<'_, T>,
    beta: T,
    c: MatMut<'_, T>,
) {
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

/// `y <- act(W x + b)` for a batch `x` (in x n) into `y` (out x n, unit row stride), split over
/// the pool by batch columns.
pub(crate) fn dense_forward<T: Float>(layer: Dense<'_, T>, x: Mat<'_, T>, mut y: MatMut<'_, T>) {
    let n = y.cols;
    match Shared::of(&mut y, true) {
        Some(sy) if n >= 2 * MIN_PART && pool::global().threads() > 1 => split(n, MIN_PART, &|r| {
            // SAFETY: the parts' column ranges are disjoint; `y` is borrowed for the whole job.
            dense_forward_serial(layer, x.cols(r.clone()), unsafe { sy.cols(r) })
        }),
        _ => dense_forward_serial(layer, x, y),
    }
}

/// [`dense_forward`] on this thread.
pub(crate) fn dense_forward_serial<T: Float>(
    layer: Dense<'_, T>,
    x: Mat<'_, T>,
    mut y: MatMut<'_, T>,
) {
    let Dense { p, s, act } = layer;
    gemm_serial(T::one(), s.weight(p), x, T::zero(), y.rb());
    let b = s.bias(p);
    let contiguous = y.rs == 1 && y.cs == y.rows;
    for j in 0..y.cols {
        let col = y.col_mut(j);
        for (z, bi) in col.iter_mut().zip(b) {
            *z += *bi;
        }
        if !contiguous {
            activate_serial(col, act);
        }
    }
    if contiguous {
        // One call over the whole batch: the vector loop runs without per-column overhead.
        let len = y.rows * y.cols;
        activate_serial(&mut y.data[..len], act);
    }
}

/// `x <- act(x)` element-wise, split over the pool.
pub(crate) fn activate<T: Float>(xs: &mut [T], act: Activation) {
    if act == Activation::Identity {
        return;
    }
    let sx = SharedSlice::of(xs);
    // SAFETY: the parts' ranges are disjoint; `xs` is borrowed for the whole job.
    split(xs.len(), MIN_ELEMS, &|r| {
        activate_serial(unsafe { sx.range(r) }, act)
    });
}

/// `x <- act(x)` element-wise on this thread.
pub(crate) fn activate_serial<T: Float>(xs: &mut [T], act: Activation) {
    match act {
        Activation::Tanh => T::tanh_in_place(xs),
        Activation::TanhFast => T::tanh_rational_in_place(xs),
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
    let parallel = n >= 2 * MIN_PART && pool::global().threads() > 1;
    // By batch columns: the activation derivative, then dL/dx = W^T dL/dz.
    let mut dx = dx;
    let sdx = dx.as_mut().map(|d| Shared::of(d, true));
    match (Shared::of(&mut dy, true), sdx) {
        (Some(sdy), None | Some(Some(_))) if parallel => {
            let sdx = sdx.flatten();
            split(n, MIN_PART, &|r| {
                // SAFETY: the parts' column ranges are disjoint; dy and dx are borrowed for
                // the whole job.
                let dyb = unsafe { sdy.cols(r.clone()) };
                let dxb = sdx.map(|d| unsafe { d.cols(r.clone()) });
                dense_backward_cols(p, s, act, y.cols(r), dyb, dxb);
            })
        }
        _ => dense_backward_cols(p, s, act, y, dy.rb(), dx),
    }
    // The weight and bias gradients, split by output rows (or input columns): every element
    // still sums over the whole batch in order.
    if let Some(grad) = grad {
        let (gw, gb) = grad[s.w..s.end()].split_at_mut(s.out * s.inp);
        let dy = dy.as_mat();
        let mut gw = MatMut::row_major(gw, s.out, s.inp);
        let by_rows = s.out >= s.inp.min(2 * MIN_PART);
        let sgw = Shared::of(&mut gw, !by_rows);
        let sgb = SharedSlice::of(gb);
        let side = if by_rows { s.out } else { s.inp };
        match sgw {
            Some(sgw) if parallel && side >= 2 * MIN_PART / 4 => {
                split(side, MIN_PART / 4, &|r| {
                    if by_rows {
                        // SAFETY: disjoint row ranges of gw and gb; borrowed for the job.
                        let g = unsafe { sgw.rows(r.clone()) };
                        gemm_serial(T::one(), dy.rows(r.clone()), x.t(), T::zero(), g);
                        bias_grad(unsafe { sgb.range(r.clone()) }, dy.rows(r));
                    } else {
                        // SAFETY: disjoint column ranges of gw; gb only in the first part.
                        let g = unsafe { sgw.cols(r.clone()) };
                        gemm_serial(T::one(), dy, x.rows(r.clone()).t(), T::zero(), g);
                        if r.start == 0 {
                            bias_grad(unsafe { sgb.range(0..s.out) }, dy);
                        }
                    }
                })
            }
            _ => {
                gemm_serial(T::one(), dy, x.t(), T::zero(), gw);
                // SAFETY: the only view of gb now.
                bias_grad(unsafe { sgb.range(0..s.out) }, dy);
            }
        }
    }
}

/// The column-wise part of [`dense_backward`] on this thread: `dy <- dy * act'`, then dx.
pub(crate) fn dense_backward_cols<T: Float>(
    p: &[T],
    s: DenseSlot,
    act: Activation,
    y: Mat<'_, T>,
    mut dy: MatMut<'_, T>,
    dx: Option<MatMut<'_, T>>,
) {
    let n = dy.cols;
    if dy.rs == 1 && dy.cs == dy.rows && y.rs == 1 && y.cs == y.rows {
        // Both contiguous: one loop over the whole batch.
        let len = dy.rows * n;
        act_derivative_serial(&mut dy.data[..len], &y.data[..len], act);
    } else {
        for j in 0..n {
            act_derivative_serial(dy.col_mut(j), y.col(j), act);
        }
    }
    if let Some(dx) = dx {
        gemm_serial(T::one(), s.weight(p).t(), dy.as_mat(), T::zero(), dx);
    }
}

/// `gb[i] <- sum_j dy[i, j]`, summed over j in order.
fn bias_grad<T: Float>(gb: &mut [T], dy: Mat<'_, T>) {
    gb.fill(T::zero());
    if dy.rs == 1 {
        // Column slices: the same sums in the same order, as a vector loop without bounds
        // checks per element.
        let gb = &mut gb[..dy.rows];
        for j in 0..dy.cols {
            for (b, d) in gb.iter_mut().zip(dy.col(j)) {
                *b += *d;
            }
        }
        return;
    }
    for j in 0..dy.cols {
        for (i, b) in gb.iter_mut().enumerate() {
            *b += dy.data[i * dy.rs + j * dy.cs];
        }
    }
}

/// `g <- g * act'(z)`, the derivative written in terms of the output `y = act(z)`, split over
/// the pool.
pub(crate) fn act_derivative<T: Float>(g: &mut [T], y: &[T], act: Activation) {
    if act == Activation::Identity {
        return;
    }
    assert_eq!(g.len(), y.len(), "act_derivative: lengths differ");
    let sg = SharedSlice::of(g);
    split(y.len(), MIN_ELEMS, &|r| {
        // SAFETY: the parts' ranges are disjoint; `g` is borrowed for the whole job.
        act_derivative_serial(unsafe { sg.range(r.clone()) }, &y[r], act)
    });
}

/// `g <- g * act'(z)` on this thread.
#[inline]
pub(crate) fn act_derivative_serial<T: Float>(g: &mut [T], y: &[T], act: Activation) {
    match act {
        Activation::Tanh | Activation::TanhFast => {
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
    let (sp, sm, sv) = (SharedSlice::of(p), SharedSlice::of(m), SharedSlice::of(v));
    split(g.len(), MIN_ELEMS, &|r| {
        // SAFETY: the parts' ranges are disjoint; p, m, v are borrowed for the whole job.
        let (p, m, v) = unsafe {
            (
                sp.range(r.clone()),
                sm.range(r.clone()),
                sv.range(r.clone()),
            )
        };
        adam_serial(p, &g[r], m, v, c)
    });
}

/// One Adam update of `p` in place on this thread (slices of equal length).
pub(crate) fn adam_serial<T: Float>(
    p: &mut [T],
    g: &[T],
    m: &mut [T],
    v: &mut [T],
    c: AdamStep<T>,
) {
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
    let st = SharedSlice::of(t);
    split(o.len(), MIN_ELEMS, &|r| {
        // SAFETY: the parts' ranges are disjoint; `t` is borrowed for the whole job.
        soft_update_serial(unsafe { st.range(r.clone()) }, &o[r], tau)
    });
}

/// `t <- tau o + (1 - tau) t` element-wise on this thread.
pub(crate) fn soft_update_serial<T: Float>(t: &mut [T], o: &[T], tau: T) {
    let keep = T::one() - tau;
    for (ti, oi) in t.iter_mut().zip(o) {
        *ti = tau * *oi + keep * *ti;
    }
}

#[cfg(test)]
pub(crate) mod tests {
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

    /// Deterministic test data in [-1, 1) (also `nn::gemm`'s tests').
    pub(crate) fn data<T: Float>(len: usize, seed: u64) -> Vec<T> {
        let mut x = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (0..len)
            .map(|_| {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                T::of_f64((x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0)
            })
            .collect()
    }

    /// Every split kernel's outputs, with this thread's pool at `threads`.
    fn outputs<T: Float>(threads: usize, shape: (usize, usize, usize)) -> Vec<Vec<T>> {
        pool::with_threads(threads, || outputs_here(shape))
    }

    fn outputs_here<T: Float>((out, inp, n): (usize, usize, usize)) -> Vec<Vec<T>> {
        let slot = DenseSlot::at(0, inp, out);
        let p = data::<T>(slot.len(), 1);
        let x = data::<T>(inp * n, 2);
        let layer = Dense::new(&p[..], slot, Activation::Tanh);
        // Forward into a strided view (every other column of a wider buffer's rows).
        let mut y = vec![T::zero(); (out + 3) * n];
        dense_forward(
            layer,
            Mat::col_major(&x, inp, n),
            MatMut::new(&mut y, out, n, 1, out + 3),
        );
        let mut yc = vec![T::zero(); out * n];
        dense_forward(
            layer,
            Mat::col_major(&x, inp, n),
            MatMut::col_major(&mut yc, out, n),
        );
        let mut dy = data::<T>(out * n, 3);
        let mut grad = vec![T::zero(); slot.len()];
        let mut dx = vec![T::zero(); inp * n];
        dense_backward(
            layer,
            Mat::col_major(&x, inp, n),
            Mat::col_major(&yc, out, n),
            MatMut::col_major(&mut dy, out, n),
            Some(&mut grad),
            Some(MatMut::col_major(&mut dx, inp, n)),
        );
        // A plain GEMM with a transposed operand and beta = 1.
        let mut c = data::<T>(out * n, 4);
        gemm(
            T::of_f64(0.5),
            Mat::row_major(&p[..out * inp], out, inp),
            Mat::row_major(&x, n, inp).t(),
            T::one(),
            MatMut::col_major(&mut c, out, n),
        );
        let mut t = data::<T>(out * n, 5);
        activate(&mut t, Activation::Tanh);
        let mut g = data::<T>(out * n, 6);
        act_derivative(&mut g, &t, Activation::Tanh);
        let (mut ap, mut am, mut av) = (p.clone(), data::<T>(p.len(), 7), data::<T>(p.len(), 8));
        for v in av.iter_mut() {
            *v = *v * *v;
        }
        let step = AdamStep {
            one_minus_beta1: T::of_f64(0.1),
            beta2: T::of_f64(0.999),
            one_minus_beta2: T::of_f64(0.001),
            step_size: T::of_f64(1e-3),
            inv_bc2_sqrt: T::of_f64(1.5),
            eps: T::of_f64(1e-8),
            weight_decay: T::zero(),
        };
        adam_update(&mut ap, &grad, &mut am, &mut av, step);
        let mut st = p.clone();
        soft_update(&mut st, &ap, T::of_f64(0.01));
        vec![y, yc, dy, grad, dx, c, t, g, ap, am, av, st]
    }

    fn bits<T: Float>(v: &[Vec<T>]) -> Vec<Vec<u64>> {
        v.iter()
            .map(|x| x.iter().map(|e| e.as_f64().to_bits()).collect())
            .collect()
    }

    #[test]
    fn split_kernels_give_the_bits_of_one_thread() {
        // Shapes that split by columns and by rows, evenly and not, and ones too small to split
        // (the last layers: out 1 and 4). Element-wise loops split only from 2 x 4096 elements.
        for shape in [
            (64, 16, 256),
            (64, 128, 256),
            (1, 64, 256),
            (4, 64, 256),
            (64, 64, 131),
            (130, 64, 64),
            (64, 64, 16),
        ] {
            let one = bits(&outputs::<f32>(1, shape));
            assert_eq!(
                one,
                bits(&outputs::<f32>(2, shape)),
                "f32 {shape:?}, 2 threads"
            );
            assert_eq!(
                one,
                bits(&outputs::<f32>(3, shape)),
                "f32 {shape:?}, 3 threads"
            );
            let one = bits(&outputs::<f64>(1, shape));
            assert_eq!(
                one,
                bits(&outputs::<f64>(2, shape)),
                "f64 {shape:?}, 2 threads"
            );
        }
    }
}
