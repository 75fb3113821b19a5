/*
 * Fused sparse online GP insert (P3 eq 7-11) for P models: the "native" CPU path of
 * fuzzyrl.gp.functional.sogp_insert (fuzzyrl/gp/native.py compiles this file on first use and
 * calls it through ctypes).
 *
 * Two functions are exported, one per scalar type, from one type-generic body (the file
 * includes itself once per type, as fuzzyrl/td_qlambda.c does):
 *
 *     int sogp_insert_f32(...);   int sogp_insert_f64(...);      (0, or 1: out of memory)
 *
 * Per model p with n = count[p] stored points (slots 0 .. n-1), in the torch path's equations
 * (functional.py's docstring has the derivation), touching only the stored n x n block of Q:
 *
 *   k_i    = exp(-0.5 |x/l - b_i/l|^2)                            i < n (0 beyond)
 *   pass 1 (reads the upper triangle of Q once, Q symmetric):
 *   q      = Q k,  pred = k^T alpha,  latent = max(1 - k.q, 0),  var = s2 + latent
 *   score_i = 1 / (Q_ii + q_i^2 / var)   lowest j, first on ties (a NaN wins, as torch.min)
 *   full = n >= S;  want = latent >= threshold (and mask);  replace = full & want & (score_j <= var)
 *   do = want & (replace | !full);  slot = full ? j : n
 *   where do:  a = Q[j, :] (copied before the update), c1 = -1 / a_j where replace else 0,
 *              q' = q + c1 q_j a,  1/g = var - c1 q_j^2,  pred' = pred + c1 q_j alpha_j,
 *              r = y - pred',  u = q' - e_slot
 *   pass 2 (reads and writes the block once):
 *   Q_ij   = (Q_ij + c1 (a_i a_j)) + g (u_i u_j)                 i, j < m = (full ? n : n + 1)
 *   alpha  = alpha + a (c1 alpha_j)^T + u (-g r)^T,  then alpha[slot] = g r,
 *   basis[slot] = x,  targets[slot] = y,  count += !full
 *
 * The products a_i a_j and u_i u_j commute exactly, so Q stays exactly symmetric (the torch path
 * rounds (c1 a_i) a_j and (c1 a_j) a_i separately: symmetric to rounding); pass 1 therefore
 * reads only the upper triangle (half the bytes). Dot products are summed in W interleaved
 * partial sums (a fixed order: the result does not depend on the thread split), so results
 * differ from the torch path (BLAS order, SLEEF exp) by rounding only; tests/gp/test_gp_native.py
 * states the tolerances. Compiled with -ffp-contract=off (no fused multiply-adds).
 *
 * Shapes (all contiguous, the state updated in place): basis [P, S, D], targets [P, S, O],
 * alpha [P, S, O], c_inv [P, S, S], count [P] int64; x [P, D]; y [P, O]; ls [P, L] (L = 1 or
 * D); noise [P]; mask [P] uint8 or NULL. Outputs [P]: inserted uint8, removed int64 (-1: none),
 * slot int64, variance. Models t0, t0 + nt, ... are processed, so callers may split P over
 * threads.
 */
#ifndef SG_T /* =========================================== first pass: headers, instantiations */

#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#define SG_CAT_(a, b) a##_##b
#define SG_CAT(a, b) SG_CAT_(a, b)
#define SG_W 16 /* interleaved partial sums of a dot product (two AVX-512 / four AVX2 vectors) */

#define SG_T float
#define SG_S f32
#define SG_EXP expf
#include __FILE__
#undef SG_T
#undef SG_S
#undef SG_EXP

#define SG_T double
#define SG_S f64
#define SG_EXP exp
#include __FILE__
#undef SG_T
#undef SG_S
#undef SG_EXP

#else /* ================================================== second pass: the type-generic body */

/* sum_j a[j] b[j], j < n, in SG_W interleaved partial sums, folded in a fixed order */
static SG_T SG_CAT(sg_dot, SG_S)(const SG_T *restrict a, const SG_T *restrict b, int64_t n) {
    SG_T acc[SG_W] = {0};
    int64_t j = 0;
    for (; j + SG_W <= n; j += SG_W)
        for (int l = 0; l < SG_W; l++) acc[l] += a[j + l] * b[j + l];
    SG_T tail = 0;
    for (; j < n; j++) tail += a[j] * b[j];
    for (int w = SG_W / 2; w >= 1; w /= 2)
        for (int l = 0; l < w; l++) acc[l] += acc[l + w];
    return acc[0] + tail;
}

/* returns sum_j row[j] k[j] and does q[j] += row[j] * ki, j < n (one read of row) */
static SG_T SG_CAT(sg_dot_axpy, SG_S)(const SG_T *restrict row, const SG_T *restrict k,
                                      SG_T *restrict q, SG_T ki, int64_t n) {
    SG_T acc[SG_W] = {0};
    int64_t j = 0;
    for (; j + SG_W <= n; j += SG_W)
        for (int l = 0; l < SG_W; l++) {
            const SG_T v = row[j + l];
            acc[l] += v * k[j + l];
            q[j + l] += v * ki;
        }
    SG_T tail = 0;
    for (; j < n; j++) {
        tail += row[j] * k[j];
        q[j] += row[j] * ki;
    }
    for (int w = SG_W / 2; w >= 1; w /= 2)
        for (int l = 0; l < w; l++) acc[l] += acc[l + w];
    return acc[0] + tail;
}

int SG_CAT(sogp_insert, SG_S)(
    SG_T *basis, SG_T *targets, SG_T *alpha, SG_T *c_inv, int64_t *count,
    int64_t P, int64_t S, int64_t D, int64_t O,
    const SG_T *x, const SG_T *y, const SG_T *ls, int64_t L, const SG_T *noise,
    const uint8_t *mask, double threshold,
    uint8_t *inserted, int64_t *removed, int64_t *slot_out, SG_T *variance,
    int64_t t0, int64_t nt) {
    /* scratch: k, q, a, u [S]; x / l [D]; 1 / l [D]; pred, alpha_j, r [O] */
    SG_T *buf = (SG_T *)malloc(sizeof(SG_T) * (size_t)(4 * S + 2 * D + 3 * O + 1));
    if (!buf) return 1;
    SG_T *restrict k = buf, *restrict q = buf + S, *restrict a = buf + 2 * S, *restrict u = buf + 3 * S;
    SG_T *xs = buf + 4 * S, *il = xs + D, *pred = il + D, *aj = pred + O, *r = aj + O;
    for (int64_t p = t0; p < P; p += nt) {
        SG_T *restrict Q = c_inv + p * S * S;
        SG_T *restrict B = basis + p * S * D, *restrict Al = alpha + p * S * O;
        const int64_t n = count[p] < S ? (count[p] > 0 ? count[p] : 0) : S;
        const int full = count[p] >= S;
        const SG_T s2 = noise[p];

        /* k = K(basis, x): the torch rbf's order (x / l - b / l, squared, summed over D) */
        for (int64_t d = 0; d < D; d++) {
            const SG_T l = ls[p * L + (L == 1 ? 0 : d)];
            xs[d] = x[p * D + d] / l;
            il[d] = l;
        }
        for (int64_t i = 0; i < n; i++) {
            SG_T d2 = 0;
            for (int64_t d = 0; d < D; d++) {
                const SG_T t = xs[d] - B[i * D + d] / il[d];
                d2 += t * t;
            }
            k[i] = SG_EXP((SG_T)-0.5 * d2);
        }

        /* pass 1: q = Q k from the upper triangle (row i: Q_ii .. Q_i,n-1) */
        for (int64_t i = 0; i < n; i++) q[i] = 0;
        for (int64_t i = 0; i < n; i++) {
            const SG_T *row = Q + i * S + i;
            q[i] += row[0] * k[i] + SG_CAT(sg_dot_axpy, SG_S)(row + 1, k + i + 1, q + i + 1, k[i], n - i - 1);
        }
        for (int64_t o = 0; o < O; o++) {
            SG_T s = 0;
            for (int64_t i = 0; i < n; i++) s += k[i] * Al[i * O + o];
            pred[o] = s;
        }
        SG_T latent = (SG_T)1 - SG_CAT(sg_dot, SG_S)(k, q, n);
        if (latent < 0) latent = 0; /* NaN stays NaN, as clamp_min */
        const SG_T var = s2 + latent;

        /* eq 11 on the augmented inverse: the lowest stored score (first on ties) */
        SG_T s_min = INFINITY;
        int64_t j = 0;
        for (int64_t i = 0; i < n; i++) {
            const SG_T sc = (SG_T)1 / (Q[i * S + i] + q[i] * q[i] / var);
            if (sc != sc) { s_min = sc; j = i; break; }
            if (sc < s_min) { s_min = sc; j = i; }
        }
        int want = latent >= (SG_T)threshold;
        if (mask) want = want && mask[p] != 0;
        const int replace = full && want && (s_min <= var);
        const int doit = want && (replace || !full);
        const int64_t slot = full ? j : n;
        inserted[p] = (uint8_t)doit;
        removed[p] = replace ? j : -1;
        slot_out[p] = slot;
        variance[p] = var;
        if (!doit) continue;

        /* removal of j folded with the insert into slot (functional.py's rank-2 form) */
        const int64_t m = full ? n : n + 1;
        SG_T c1 = 0, cq = 0, qj = 0;
        if (replace) {
            for (int64_t i = 0; i < n; i++) a[i] = Q[j * S + i];
            c1 = -(SG_T)1 / a[j];
            qj = q[j];
            cq = c1 * qj;
            for (int64_t i = 0; i < n; i++) q[i] = q[i] + cq * a[i];
            for (int64_t o = 0; o < O; o++) {
                aj[o] = Al[j * O + o];
                pred[o] = pred[o] + cq * aj[o];
            }
        }
        const SG_T g = (SG_T)1 / (var - cq * qj);
        for (int64_t o = 0; o < O; o++) r[o] = y[p * O + o] - pred[o];
        if (!full) q[n] = 0;
        for (int64_t i = 0; i < m; i++) u[i] = q[i];
        u[slot] -= 1;

        /* pass 2: Q += c1 a a^T + g u u^T over the m x m block, one read and one write */
        if (replace) {
            for (int64_t i = 0; i < m; i++) {
                SG_T *restrict row = Q + i * S;
                const SG_T ai = a[i], ui = u[i];
                for (int64_t c = 0; c < m; c++) row[c] = (row[c] + c1 * (ai * a[c])) + g * (ui * u[c]);
            }
        } else {
            for (int64_t i = 0; i < m; i++) {
                SG_T *restrict row = Q + i * S;
                const SG_T ui = u[i];
                for (int64_t c = 0; c < m; c++) row[c] = row[c] + g * (ui * u[c]);
            }
        }
        for (int64_t o = 0; o < O; o++) {
            const SG_T ca = replace ? c1 * aj[o] : 0, gr = -g * r[o];
            for (int64_t i = 0; i < m; i++) {
                SG_T v = Al[i * O + o];
                if (replace) v = v + a[i] * ca;
                Al[i * O + o] = v + u[i] * gr;
            }
            Al[slot * O + o] = g * r[o];
        }
        for (int64_t d = 0; d < D; d++) B[slot * D + d] = x[p * D + d];
        for (int64_t o = 0; o < O; o++) targets[(p * S + slot) * O + o] = y[p * O + o];
        if (!full) count[p] += 1;
    }
    free(buf);
    return 0;
}

/*
 * Prediction (eq 5-6) at N queries per model, reading the upper triangle of the stored block
 * once (each row is used for all N queries while it is in cache):
 *
 *   k_ni = exp(-0.5 |x_n/l - b_i/l|^2),  mean_n = k_n^T alpha,
 *   var_n = max(1 - k_n^T Q k_n, 0) (+ s2),  k^T Q k = sum_i k_i (Q_ii k_i + 2 sum_{j>i} Q_ij k_j)
 *
 * x [P, N, D]; mean [P, N, O]; var [P, N]; scratch for the N x S kernel matrix is allocated
 * per call (1: out of memory).
 */
int SG_CAT(sogp_predict, SG_S)(
    const SG_T *basis, const SG_T *alpha, const SG_T *c_inv, const int64_t *count,
    int64_t P, int64_t S, int64_t D, int64_t O, const SG_T *x, int64_t N,
    const SG_T *ls, int64_t L, const SG_T *noise, int include_noise,
    SG_T *mean, SG_T *var, int64_t t0, int64_t nt) {
    SG_T *buf = (SG_T *)malloc(sizeof(SG_T) * (size_t)(N * S + N + D * (N + 1)));
    if (!buf) return 1;
    SG_T *kk = buf, *quad = buf + N * S, *il = quad + N, *xs = il + D;
    for (int64_t p = t0; p < P; p += nt) {
        const SG_T *Q = c_inv + p * S * S, *B = basis + p * S * D, *Al = alpha + p * S * O;
        const int64_t n = count[p] < S ? (count[p] > 0 ? count[p] : 0) : S;
        for (int64_t d = 0; d < D; d++) il[d] = ls[p * L + (L == 1 ? 0 : d)];
        for (int64_t c = 0; c < N; c++)
            for (int64_t d = 0; d < D; d++) xs[c * D + d] = x[(p * N + c) * D + d] / il[d];
        for (int64_t c = 0; c < N; c++) {
            SG_T *k = kk + c * S;
            for (int64_t i = 0; i < n; i++) {
                SG_T d2 = 0;
                for (int64_t d = 0; d < D; d++) {
                    const SG_T t = xs[c * D + d] - B[i * D + d] / il[d];
                    d2 += t * t;
                }
                k[i] = SG_EXP((SG_T)-0.5 * d2);
            }
            quad[c] = 0;
            for (int64_t o = 0; o < O; o++) {
                SG_T s = 0;
                for (int64_t i = 0; i < n; i++) s += k[i] * Al[i * O + o];
                mean[(p * N + c) * O + o] = s;
            }
        }
        for (int64_t i = 0; i < n; i++) {
            const SG_T *row = Q + i * S + i;
            for (int64_t c = 0; c < N; c++) {
                const SG_T *k = kk + c * S + i;
                const SG_T off = SG_CAT(sg_dot, SG_S)(row + 1, k + 1, n - i - 1);
                quad[c] += k[0] * (row[0] * k[0] + (SG_T)2 * off);
            }
        }
        for (int64_t c = 0; c < N; c++) {
            SG_T v = (SG_T)1 - quad[c];
            if (v < 0) v = 0;
            var[p * N + c] = include_noise ? v + noise[p] : v;
        }
    }
    free(buf);
    return 0;
}

#endif
