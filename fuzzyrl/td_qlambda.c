/*
 * Fused on-line Q(lambda) update with replacing traces for P tabular learners: the "native"
 * CPU path of fuzzyrl.td.q_lambda_update (td_native.py compiles this file on first use and
 * calls it through ctypes).
 *
 * Two functions are exported, one per scalar type, from one type-generic body (the file
 * includes itself once per type, as fuzzyrl/art/fuzzy_art_kernel.c does):
 *
 *     void td_qlambda_f32(float *q, float *e, ...);   void td_qlambda_f64(double *q, ...);
 *
 * Per learner p, in the torch path's order of operations (compiled with -ffp-contract=off, so
 * no fused multiply-add: the result is bit-identical to fuzzyrl.td's torch code):
 *
 *     v      = max_b q[p, s_next, b]  (NaN propagates, as torch.amax);  0 where done
 *     delta  = ((v * gk) + r) - q[p, s, a];   step = delta * alpha      (0 where masked out)
 *     cut:   e[p] = 0 where Watkins' greedy_taken is false (and p is not masked out)
 *     e[p, s, a] = 1 (where not masked out)
 *     q[p] = q[p] + e[p] * step;   e[p] = e[p] * d
 *     d = 1 where masked out, else 0 where done or truncated, else decay
 *
 * Shapes: q, e [P, S, A] contiguous; s, a, s_next [P] int64; r [P] of the table's type;
 * done, truncated, mask, greedy [P] uint8 (NULL: absent); alpha, gk, decay either scalars
 * (the *_v pointer NULL) or [P] arrays of the table's type. Learners t0, t0 + nt, ... are
 * processed, so callers may split P over threads.
 */
#ifndef TDQ_T /* ========================================== first pass: headers, instantiations */

#include <math.h>
#include <stdint.h>

#define TDQ_CAT_(a, b) a##_##b
#define TDQ_CAT(a, b) TDQ_CAT_(a, b)

#define TDQ_T float
#define TDQ_S f32
#include __FILE__
#undef TDQ_T
#undef TDQ_S

#define TDQ_T double
#define TDQ_S f64
#include __FILE__
#undef TDQ_T
#undef TDQ_S

#else /* ================================================= second pass: the type-generic body */

void TDQ_CAT(td_qlambda, TDQ_S)(
    TDQ_T *q, TDQ_T *e, int64_t P, int64_t S, int64_t A,
    const int64_t *s, const int64_t *a, const TDQ_T *r, const int64_t *s1,
    const uint8_t *done, const uint8_t *truncated, const uint8_t *mask, const uint8_t *greedy,
    TDQ_T alpha, const TDQ_T *alpha_v, TDQ_T gk, const TDQ_T *gk_v,
    TDQ_T decay, const TDQ_T *decay_v, int64_t t0, int64_t nt) {
    const int64_t SA = S * A;
    (void)S;
    for (int64_t p = t0; p < P; p += nt) {
        TDQ_T *restrict qp = q + p * SA, *restrict ep = e + p * SA;
        const TDQ_T *row = q + p * SA + s1[p] * A;
        const int on = mask ? mask[p] != 0 : 1;
        const int end = done[p] != 0 || (truncated && truncated[p] != 0);
        TDQ_T v = row[0];
        int nan = v != v;
        for (int64_t b = 1; b < A; ++b) {
            TDQ_T x = row[b];
            v = x > v ? x : v;
            nan |= x != x;
        }
        if (nan) v = (TDQ_T)NAN; /* torch.amax propagates NaN */
        if (done[p]) v = (TDQ_T)0;
        const int64_t i = s[p] * A + a[p];
        TDQ_T t = v * (gk_v ? gk_v[p] : gk);
        TDQ_T delta = (t + r[p]) - qp[i];
        TDQ_T step = on ? delta * (alpha_v ? alpha_v[p] : alpha) : (TDQ_T)0;
        TDQ_T d = !on ? (TDQ_T)1 : (end ? (TDQ_T)0 : (decay_v ? decay_v[p] : decay));
        if (greedy && on && !greedy[p])
            for (int64_t j = 0; j < SA; ++j) ep[j] = (TDQ_T)0;
        if (on) ep[i] = (TDQ_T)1;
        for (int64_t j = 0; j < SA; ++j) {
            TDQ_T x = ep[j] * step;
            qp[j] = qp[j] + x;
            ep[j] = ep[j] * d;
        }
    }
}

#endif
