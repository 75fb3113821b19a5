/*
 * Fuzzy ART learning kernel for the "native" backend of fuzzyrl.art (see native.py, which
 * compiles this file on first use and calls it through ctypes).
 *
 * One function per scalar type is exported:
 *
 *     int art_learn_f32(float *W, ...);    int art_learn_f64(double *W, ...);
 *
 * Both come from one type-generic body below. The file includes itself: the first pass (ART_T
 * not defined) includes the headers, defines the shared constants and then includes this file
 * once per type with ART_T & co. defined; that second pass compiles the body. Inside the body
 * every name is spelled without its type suffix (T the scalar type, vec_t, fold1, art_learn,
 * ...); the #defines at its top append ART_S (fold1 -> fold1_f32) and are #undef'd at its end.
 * The file stands alone: `cc -O3 -shared -fPIC fuzzy_art_kernel.c -o x.so -lm` builds it.
 *
 * Shapes (fuzzyrl DESIGN.md section 2): P networks, K category capacity, D = 2M complement-coded
 * width, B inputs, L the inputs scored per block. A network's prototypes are feature-major,
 * [D, K] with row stride ld, so each SIMD vector holds VL consecutive categories of one feature.
 */
#ifndef ART_T /* ===================== first pass: headers, constants, the two instantiations */

#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <math.h>
#if defined(__AVX__)
#include <immintrin.h>
#endif
#define ART_ROWS 4   /* inputs per register tile */
#define ART_VECS 2   /* SIMD vectors of categories per register tile */

#define ART_CAT_(a, b) a##_##b
#define ART_CAT(a, b) ART_CAT_(a, b)
#define ART_NAME(name) ART_CAT(name, ART_S) /* fold1 -> fold1_f32 */

/* ART_T scalar type, ART_I same-width integer, ART_S name suffix, ART_MIN / ART_MSK x86 builtins
   (vector min, lane sign mask), ART_EPS the unit roundoff of ART_T, ART_NEXT nextafter,
   ART_SET1 the AVX broadcast */
#define ART_T float
#define ART_I int32_t
#define ART_S f32
#define ART_MIN __builtin_ia32_minps256
#define ART_MSK __builtin_ia32_movmskps256
#define ART_EPS 5.9604644775390625e-08
#define ART_NEXT nextafterf
#define ART_SET1 _mm256_set1_ps
#include __FILE__
#undef ART_T
#undef ART_I
#undef ART_S
#undef ART_MIN
#undef ART_MSK
#undef ART_EPS
#undef ART_NEXT
#undef ART_SET1

#define ART_T double
#define ART_I int64_t
#define ART_S f64
#define ART_MIN __builtin_ia32_minpd256
#define ART_MSK __builtin_ia32_movmskpd256
#define ART_EPS 1.1102230246251565e-16
#define ART_NEXT nextafter
#define ART_SET1 _mm256_set1_pd
#include __FILE__
#undef ART_T
#undef ART_I
#undef ART_S
#undef ART_MIN
#undef ART_MSK
#undef ART_EPS
#undef ART_NEXT
#undef ART_SET1

#else /* ============================================ second pass: the body, for one ART_T */

#define T ART_T
#define vec_t ART_NAME(v)    /* VL lanes of T (32 bytes: AVX) */
#define vecu_t ART_NAME(vu)  /* the same, aligned only as T (unaligned loads) */
#define veci_t ART_NAME(vi)  /* VL lanes of ART_I: comparison masks */
#define ctx_t ART_NAME(ctx)
#define vmin ART_NAME(vmin)
#define vsplat ART_NAME(vsplat)
#define vany ART_NAME(vany)
#define smatch ART_NAME(smatch)
#define snorm ART_NAME(snorm)
#define choice ART_NAME(choice)
#define key ART_NAME(key)
#define fold1 ART_NAME(fold1)
#define fold ART_NAME(fold)
#define tile ART_NAME(tile)
#define score_block ART_NAME(score_block)
#define art_learn ART_NAME(art_learn)

typedef T vec_t __attribute__((vector_size(32)));
typedef T vecu_t __attribute__((vector_size(32), aligned(sizeof(T))));
typedef ART_I veci_t __attribute__((vector_size(32)));
#define VL ((int64_t)(32 / sizeof(T)))
/* candidates for the exact argmax: within 16 roundoffs of the best exact choice so far */
#define MARGIN ((T)1 - (T)16 * (T)ART_EPS)

static inline vec_t vmin(vec_t a, vec_t b) {  /* a < b ? a : b, lane-wise */
#if defined(__AVX__)
    return ART_MIN(a, b);
#else
    veci_t m = a < b;
    return (vec_t)(((veci_t)a & m) | ((veci_t)b & ~m));
#endif
}
static inline vec_t vsplat(T a) {  /* one broadcast instruction, not VL inserts */
#if defined(__AVX__)
    return (vec_t)ART_SET1(a);
#else
    vec_t v; for (int j = 0; j < VL; j++) v[j] = a; return v;
#endif
}
static inline int vany(veci_t m) {
#if defined(__AVX__)
    return ART_MSK((vec_t)m) != 0;
#else
    ART_I r = 0; for (int j = 0; j < VL; j++) r |= m[j]; return r != 0;
#endif
}

/* |x ^ w_k|, summed in feature order (the same order as every vector lane below) */
static inline T smatch(const T *x, const T *W, int64_t ld, int64_t k, int64_t D) {
    T s = 0;
    for (int64_t i = 0; i < D; i++) { T w = W[i * ld + k]; s += (w < x[i]) ? w : x[i]; }
    return s;
}
static inline T snorm(const T *W, int64_t ld, int64_t k, int64_t D) {
    T s = 0;
    for (int64_t i = 0; i < D; i++) s += W[i * ld + k];
    return s;
}
static inline T choice(T s, T nrm, T alpha) {
    T den = alpha + nrm;
    return den > 0 ? s / den : (T)1;
}

typedef struct {
    T alpha, smin;   /* smin: the least s with s / M >= rho (vigilance as one compare) */
    int textbook;
    T *N;            /* |w_k|, refreshed by every scoring pass */
} ctx_t;

/* ranking key: T, or -inf where the textbook search would reset (fails vigilance) */
static inline T key(const ctx_t *c, T s, int64_t k) {
    if (c->textbook && !(s >= c->smin)) return -INFINITY;
    return choice(s, c->N[k], c->alpha);
}
static inline void fold1(const ctx_t *c, T s, int64_t k, T *qb, int64_t *kb) {
    T q = key(c, s, k);
    if (q > *qb || (q == *qb && k < *kb)) { *qb = q; *kb = k; }
}

/* Fold VL categories k0.. with match sums s into the running best (qb, kb) of one input.
   a = s * rc (rc = 1 / (alpha + |w|)) is within 3 roundoffs of the exact T = s / (alpha + |w|),
   so lanes with a < MARGIN * qb cannot reach qb: only the rest get the exact division. Lanes
   with alpha + |w| == 0 (T = 1 by definition) are always scored exactly. */
static inline void fold(const ctx_t *c, vec_t s, vec_t rc, veci_t zero, int64_t k0,
                        T *qb, int64_t *kb) {
    veci_t m = (s * rc) >= vsplat(*qb * MARGIN);
    if (c->textbook) m &= (s >= vsplat(c->smin));
    m |= zero;
    if (!vany(m)) return;
    for (int j = 0; j < VL; j++)
        if (m[j]) fold1(c, s[j], k0 + j, qb, kb);
}

/* match sums of ROWS inputs against one tile of ART_VECS * VL categories, folded into their
   running bests; ROWS is a literal at every call, so each variant is compiled separately */
static inline __attribute__((always_inline)) void tile(
        const ctx_t *c, const T *W, int64_t ld, int64_t D, int64_t k0, const T *X, int ROWS,
        const vec_t *rc, const veci_t *zero, T *qb, int64_t *kb) {
    vec_t acc[ART_ROWS][ART_VECS];
    for (int r = 0; r < ROWS; r++) for (int v = 0; v < ART_VECS; v++) acc[r][v] = (vec_t){0};
    for (int64_t i = 0; i < D; i++) {
        vec_t w[ART_VECS];
        for (int v = 0; v < ART_VECS; v++) w[v] = *(const vecu_t *)(W + i * ld + k0 + v * VL);
        for (int r = 0; r < ROWS; r++) {
            vec_t x = vsplat(X[r * D + i]);
            for (int v = 0; v < ART_VECS; v++) acc[r][v] += vmin(w[v], x);
        }
    }
    for (int r = 0; r < ROWS; r++)
        for (int v = 0; v < ART_VECS; v++) fold(c, acc[r][v], rc[v], zero[v], k0 + v * VL, qb + r, kb + r);
}

/* For inputs l < R: (qb[l], kb[l]) = the best key (first index of the max) over categories
   k < n, in one register-tiled pass over the prototypes -- each tile of prototypes is loaded
   once for all R inputs -- which also refreshes the norms N[k < n]. */
static void score_block(const ctx_t *c, const T *W, int64_t ld, int64_t D, int64_t n,
                        const T *X, int64_t R, T *qb, int64_t *kb) {
    const int64_t TK = ART_VECS * VL;
    int64_t nt = n - n % TK, r4 = R - R % ART_ROWS;
    for (int64_t l = 0; l < R; l++) { qb[l] = -INFINITY; kb[l] = -1; }
    for (int64_t k0 = 0; k0 < nt; k0 += TK) {
        /* norms of this tile, in feature order (this also pulls the tile into L1) */
        vec_t nv[ART_VECS], rc[ART_VECS];
        veci_t zero[ART_VECS];
        for (int v = 0; v < ART_VECS; v++) nv[v] = (vec_t){0};
        for (int64_t i = 0; i < D; i++)
            for (int v = 0; v < ART_VECS; v++) nv[v] += *(const vecu_t *)(W + i * ld + k0 + v * VL);
        for (int v = 0; v < ART_VECS; v++) {
            *(vecu_t *)(c->N + k0 + v * VL) = nv[v];
            vec_t den = vsplat(c->alpha) + nv[v];
            zero[v] = den <= (vec_t){0};
            vec_t safe = (vec_t)(((veci_t)den & ~zero[v]) | ((veci_t)vsplat(1) & zero[v]));
            rc[v] = vsplat(1) / safe;
        }
        int64_t l0 = 0;
        for (; l0 < r4; l0 += ART_ROWS) tile(c, W, ld, D, k0, X + l0 * D, ART_ROWS, rc, zero, qb + l0, kb + l0);
        for (; l0 < R; l0++) tile(c, W, ld, D, k0, X + l0 * D, 1, rc, zero, qb + l0, kb + l0);
    }
    for (int64_t k = nt; k < n; k++) {
        c->N[k] = snorm(W, ld, k, D);
        for (int64_t l = 0; l < R; l++) fold1(c, smatch(X + l * D, W, ld, k, D), k, qb + l, kb + l);
    }
}

/*
 * Learn B inputs in order for networks p = p0, p0 + pstep, ... < p1.
 * W + p * wsp: network p's prototypes, element (feature i, category k) at [i * ld + k].
 * X + p * xsp: its inputs, input t at [t * D]. variant: 0 = P4, 1 = textbook.
 * on_full: 0 = error (stop the network, err_t[p] = t), 1 = winner.
 * Returns 0, or -1 if scratch memory could not be allocated.
 */
int art_learn(T *W, int64_t wsp, int64_t ld, int64_t *count, int64_t K, int64_t D,
              const T *X, int64_t xsp, int64_t B,
              const T *rho_p, const T *beta_p, const T *alpha_p, const uint8_t *active,
              int variant, int on_full, int64_t L,
              int64_t *cat, uint8_t *flags, int64_t *err_t,
              int64_t p0, int64_t p1, int64_t pstep) {
    const int textbook = variant == 1;
    const T M = (T)(D / 2);
    if (L < 1) L = 1;
    T *N = (T *)malloc(sizeof(T) * (size_t)(K + 2 * VL));
    T *xb = (T *)malloc(sizeof(T) * (size_t)((L + 1) * D));
    T *wn = (T *)malloc(sizeof(T) * (size_t)D);
    T *qb = (T *)malloc(sizeof(T) * (size_t)(L + 1));
    int64_t *kb = (int64_t *)malloc(sizeof(int64_t) * (size_t)(L + 1));
    uint8_t *touched = (uint8_t *)calloc((size_t)(K + 1), 1);
    int64_t *tl = (int64_t *)malloc(sizeof(int64_t) * (size_t)(L + 1));
    if (!N || !xb || !wn || !qb || !kb || !touched || !tl) {
        free(N); free(xb); free(wn); free(qb); free(kb); free(touched); free(tl);
        return -1;
    }
    for (int64_t p = p0; p < p1; p += pstep) {
        int64_t *cp = cat + p * B;
        uint8_t *fp = flags + p * B;
        err_t[p] = -1;
        if (active && !active[p]) {
            for (int64_t t = 0; t < B; t++) { cp[t] = -1; fp[t] = 0; }
            continue;
        }
        T *Wp = W + p * wsp;
        const T *Xp = X + p * xsp;
        const T rho = rho_p[p], beta = beta_p[p], alpha = alpha_p[p];
        ctx_t c;
        c.alpha = alpha; c.textbook = textbook; c.N = N;
        /* smin: fl(s / M) is monotone in s, so {s : s / M >= rho} = [smin, inf) */
        T sm = rho * M;
        for (int it = 0; it < 64 && sm / M >= rho; it++) sm = ART_NEXT(sm, -INFINITY);
        for (int it = 0; it < 64 && !(sm / M >= rho); it++) sm = ART_NEXT(sm, INFINITY);
        c.smin = sm;
        int64_t n = count[p];
        int stopped = 0;
        for (int64_t t0 = 0; t0 < B && !stopped; t0 += L) {
            int64_t Lb = (B - t0 < L) ? B - t0 : L;
            int64_t n0 = n, ntl = 0;
            memcpy(xb, Xp + t0 * D, sizeof(T) * (size_t)(Lb * D));
            /* 1. score the whole block against the categories as they are now */
            score_block(&c, Wp, ld, D, n0, xb, Lb, qb, kb);
            /* 2. resolve the inputs in order; only categories changed (touched) or created
                  since the block started need fresh scores */
            for (int64_t l = 0; l < Lb; l++) {
                const T *x = xb + l * D;
                int64_t t = t0 + l;
                T bv = qb[l]; int64_t bk = kb[l];  /* snapshot winner among categories < n0 */
                if (bk >= 0 && touched[bk]) {         /* stale: score this input afresh (rare) */
                    memcpy(xb + Lb * D, x, sizeof(T) * (size_t)D);
                    score_block(&c, Wp, ld, D, n0, xb + Lb * D, 1, qb + Lb, kb + Lb);
                    bv = qb[Lb]; bk = kb[Lb];
                } else {
                    for (int64_t u = 0; u < ntl; u++) fold1(&c, smatch(x, Wp, ld, tl[u], D), tl[u], &bv, &bk);
                }
                for (int64_t k = n0; k < n; k++)      /* created in this block */
                    fold1(&c, smatch(x, Wp, ld, k, D), k, &bv, &bk);
                int resonate;
                if (textbook) resonate = bv > -INFINITY;
                else resonate = n > 0 && smatch(x, Wp, ld, bk, D) >= c.smin;
                if (resonate) {
                    int changed = 0;
                    for (int64_t i = 0; i < D; i++) {
                        T w = Wp[i * ld + bk];
                        T src = textbook ? ((w < x[i]) ? w : x[i]) : x[i];
                        T nw = beta * src + (1 - beta) * w;
                        wn[i] = nw;
                        changed |= nw != w;
                    }
                    if (changed) {
                        for (int64_t i = 0; i < D; i++) Wp[i * ld + bk] = wn[i];
                        N[bk] = snorm(Wp, ld, bk, D);
                        if (bk < n0 && !touched[bk]) { touched[bk] = 1; tl[ntl++] = bk; }
                    }
                    cp[t] = bk; fp[t] = 2;
                } else if (n < K) {
                    for (int64_t i = 0; i < D; i++) Wp[i * ld + n] = x[i];
                    N[n] = snorm(Wp, ld, n, D);
                    cp[t] = n; fp[t] = 1;
                    n++;
                } else if (on_full == 1) {  /* full: the winner, without learning */
                    int64_t j = bk;
                    if (textbook) {
                        T best = -INFINITY; j = 0;
                        for (int64_t k = 0; k < n; k++) {
                            T v = choice(smatch(x, Wp, ld, k, D), N[k], alpha);
                            if (v > best) { best = v; j = k; }
                        }
                    }
                    cp[t] = j; fp[t] = 0;
                } else {
                    err_t[p] = t;
                    for (int64_t u = t; u < B; u++) { cp[u] = -1; fp[u] = 0; }
                    stopped = 1;
                    break;
                }
            }
            for (int64_t u = 0; u < ntl; u++) touched[tl[u]] = 0;
        }
        count[p] = n;
    }
    free(N); free(xb); free(wn); free(qb); free(kb); free(touched); free(tl);
    return 0;
}

#undef T
#undef vec_t
#undef vecu_t
#undef veci_t
#undef ctx_t
#undef vmin
#undef vsplat
#undef vany
#undef smatch
#undef snorm
#undef choice
#undef key
#undef fold1
#undef fold
#undef tile
#undef score_block
#undef art_learn
#undef VL
#undef MARGIN

#endif /* ART_T */
