/*
 * One real-valued GA generation's offspring for G populations in one call: the "native" CPU
 * path of fuzzyrl.ga.ga_offspring (ga_native.py compiles this file on first use and calls it
 * through ctypes).
 *
 * Two functions are exported, one per gene type, from one type-generic body (the file includes
 * itself once per type, as fuzzyrl/art/fuzzy_art_kernel.c does):
 *
 *     int ga_offspring_f32(const ga_job *job);    int ga_offspring_f64(const ga_job *job);
 *
 * plus two helpers the tests call directly: ga_hash_fill (keyed uniforms) and ga_mutation_z
 * (the mutation normals). Per population g, in ga_offspring's order and with its arithmetic
 * (compiled with -ffp-contract=off: no fused multiply-adds, every operation rounded as torch
 * rounds it):
 *
 *   1. rank: stable descending order of the cleaned fitness (NaN -> -inf), n = valid count
 *      (fitness > -inf; all N if none is valid);
 *   2. selection: 2 P tournaments of k contestants, rank r = (int64)(u * (float)n), winner =
 *      order[min(min_t r, n - 1)]; pair p's parents are tournaments p and P + p;
 *   3. crossover: pair p crosses iff u < pc; BLX gamma = ((1 + 2 alpha) u - alpha) * do, per gene
 *      (float), d = gamma (b - a), c1 = a + d, c2 = b - d; or arithmetic, lam = do ? u : 1,
 *      c1 = lam a + (1 - lam) b, c2 = (1 - lam) a + lam b; children 0..P-1 are the c1, P..K-1
 *      the c2 (the last dropped when K = N - e is odd);
 *   4. mutation: gene hits iff u < pm; v = clamp(u (2 / pm) - 1, +-(1 - 1e-6)) in float,
 *      z = sqrt2 * erfinv(v) with erfinv(v) correctly rounded to float (Wichura's AS 241 in
 *      double; torch's CPU erfinv is MKL's, 1 ulp off that for ~0.03% of values, so only these
 *      z can differ from the torch path's), x = x + sigma[l] z (in float for double genes with
 *      one 0-dim sigma, as torch's type promotion does); then clamp to [low, high] (torch's
 *      vector clamp: NaN propagates);
 *   5. elitism: out rows 0..e-1 = genes[order[0..e-1]], rows e..N-1 = the children.
 *
 * With check_finite, the first NaN/inf gene of g0 .. g1-1 is reported in *bad (ga_offspring's
 * check, fused). With stream (outputs larger than the cache), the children are built in scratch
 * and written with non-temporal stores. Population g + 1's genes are prefetched into L2 while g
 * is computed.
 *
 * Uniforms: either read from u_sel [G, 2P, k], u_do [G, P], u_x [G, P, L] (BLX) or [G, P]
 * (arithmetic) and u_mut [G, K, L] (float32, as a UniformSource gave them), or, when u_sel is
 * NULL, generated here exactly as fuzzyrl.rng.hash_uniform does (splitmix64 finaliser over
 * (seed, member, counter, index), top 24 bits): the four draws use counters c, c+1, c+2, c+3 of
 * each population's member id. Non-crossing BLX pairs draw a factor only where it can show in
 * the result (a or b zero, or b - a not finite: the sign of 0 * gamma); elsewhere c1 = a, c2 = b
 * exactly.
 *
 * Populations g0 .. g1-1 are processed, so callers may split G over threads. Returns 0, or 1
 * when scratch memory could not be allocated. Vectorised for AVX2 where the compiler targets it
 * (-march=native; GCC vectorises the 64-bit hash, the erfinv and the element-wise passes, and
 * the hit compaction uses intrinsics), plain C elsewhere.
 */
#ifndef GA_T /* ========================================== first pass: headers, shared code */

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#if defined(__AVX2__) || defined(__SSE__)
#include <immintrin.h>
#endif

#define GA_CAT_(a, b) a##_##b
#define GA_CAT(a, b) GA_CAT_(a, b)
#define GA_SORT_COUNT 128 /* N up to this: O(N^2) branch-free counting rank, else merge sort */

typedef struct {
    const void *genes;      /* [G, N, L] gene type, contiguous */
    const double *fitness;  /* [G, N] */
    void *out;              /* [G, N, L] gene type, contiguous, not aliasing genes */
    const void *sigma;      /* [L] gene type (already scaled by high - low when relative) */
    const void *low, *high; /* [L] gene type, or NULL */
    const float *u_sel, *u_do, *u_x, *u_mut; /* uniforms given (all NULL: keyed, in-kernel) */
    const int64_t *members, *counters;       /* [G] keyed mode */
    int64_t seed;
    int64_t G, N, L, elite, tsize, arith;
    int64_t sigma_f32;  /* double genes, 0-dim sigma: torch forms sigma * z in float32 */
    int64_t sigma_same; /* sigma[l] is the same for every gene */
    float pc, pm, blx_scale, blx_shift, mut_scale, v_lo, v_hi, sqrt2;
    int64_t stream;       /* 1: write the output with non-temporal stores (it exceeds the cache) */
    int64_t check_finite; /* 1: report the first non-finite gene of g0 .. g1-1 in *bad */
    int64_t *bad;         /* flat index into genes, or -1 */
    int64_t g0, g1;
} ga_job;

/* splitmix64's finaliser, as fuzzyrl.rng._mix (int64 wrap-around == uint64 arithmetic) */
static inline uint64_t ga_mix(uint64_t z) {
    z += 0x9E3779B97F4A7C15ull;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

/* the key of one draw: hash_uniform(seed, member, counter, .) up to the index */
static inline uint64_t ga_key(int64_t seed, int64_t member, int64_t counter) {
    uint64_t z = ga_mix((uint64_t)seed ^ ga_mix((uint64_t)member * 2654435761ull + 1ull));
    return ga_mix(z ^ ((uint64_t)counter * 40503ull + 7ull));
}

/* u[i] = hash_uniform(key, i0 + i): the last xor-shift of the mix cannot change the top 24
   bits ((z ^ z >> 31) >> 40 == z >> 40), so it is left out. Vectorises (AVX2: 4 lanes). */
static void ga_fill(float *restrict u, uint64_t key, int64_t i0, int64_t n) {
    for (int64_t i = 0; i < n; ++i) {
        uint64_t z = (key ^ (uint64_t)(i0 + i)) + 0x9E3779B97F4A7C15ull;
        z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
        z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
        u[i] = (float)(int32_t)(z >> 40) * 0x1p-24f;
    }
}

static inline float ga_u1(uint64_t key, int64_t i) {
    float u;
    ga_fill(&u, key, i, 1);
    return u;
}

/* log(x) for normal x > 0, branch-free so that loops over it vectorise: x = m 2^e with m in
   [sqrt(1/2), sqrt(2)), log m = 2 atanh(s), s = (m - 1) / (m + 1), |s| < 0.172, series to s^15
   (truncation < 1e-13 relative) */
static inline double ga_log(double x) {
    uint64_t b, mb, eb;
    memcpy(&b, &x, 8);
    mb = (b & 0x000FFFFFFFFFFFFFull) | 0x3FF0000000000000ull;
    eb = 0x4330000000000000ull | (b >> 52); /* 2^52 + biased exponent, exactly */
    double m, e;
    memcpy(&m, &mb, 8);
    memcpy(&e, &eb, 8);
    e = e - (4503599627370496.0 + 1023.0);
    const int big = m > 1.4142135623730951;
    m = big ? m * 0.5 : m;
    e = big ? e + 1.0 : e;
    const double s = (m - 1.0) / (m + 1.0), s2 = s * s;
    double p = 1.0 / 15.0;
    p = 1.0 / 13.0 + p * s2;
    p = 1.0 / 11.0 + p * s2;
    p = 1.0 / 9.0 + p * s2;
    p = 1.0 / 7.0 + p * s2;
    p = 1.0 / 5.0 + p * s2;
    p = 1.0 / 3.0 + p * s2;
    p = 1.0 + p * s2;
    return e * 0.69314718055994530942 + 2.0 * s * p;
}

/* The normal quantile in double by Wichura's AS 241 (PPND16, Applied Statistics 37, 1988;
   relative error ~1e-16): q = p - 1/2; |q| <= 0.425: q A(r) / B(r), r = 0.180625 - q^2;
   else r = sqrt(-log(min(p, 1 - p))) (<= 5 for p >= 5e-7: v is clipped to 1 - 1e-6),
   C(r - 1.6) / D(r - 1.6), negated where q < 0. */
static inline double ga_ppnd_central(double q) {
    const double r = 0.180625 - q * q;
    const double num = (((((((2.5090809287301226727e+3 * r + 3.3430575583588128105e+4) * r +
                             6.7265770927008700853e+4) * r + 4.5921953931549871457e+4) * r +
                           1.3731693765509461125e+4) * r + 1.9715909503065514427e+3) * r +
                         1.3314166789178437745e+2) * r + 3.3871328727963666080e+0);
    const double den = (((((((5.2264952788528545610e+3 * r + 2.8729085735721942674e+4) * r +
                             3.9307895800092710610e+4) * r + 2.1213794301586595867e+4) * r +
                           5.3941960214247511077e+3) * r + 6.8718700749205790830e+2) * r +
                         4.2313330701600911252e+1) * r + 1.0);
    return q * num / den;
}

static inline double ga_ppnd_tail(double q) { /* 0.425 < |q| <= 0.5 - 5e-7 */
    const double aq = q < 0 ? -q : q;
    const double r = sqrt(-ga_log(0.5 - aq)) - 1.6; /* 0.5 - |q| = min(p, 1 - p), exact */
    const double num = (((((((7.74545014278341407640e-4 * r + 2.27238449892691845833e-2) * r +
                             2.41780725177450611770e-1) * r + 1.27045825245236838258e+0) * r +
                           3.64784832476320460504e+0) * r + 5.76949722146069140550e+0) * r +
                         4.63033784615654529590e+0) * r + 1.42343711074968357734e+0);
    const double den = (((((((1.05075007164441684324e-9 * r + 5.47593808499534494600e-4) * r +
                             1.51986665636164571966e-2) * r + 1.48103976427480074590e-1) * r +
                           6.89767334985100004550e-1) * r + 1.67638483018380384940e+0) * r +
                         2.05319162663775882187e+0) * r + 1.0);
    const double x = num / den;
    return q < 0 ? -x : x;
}

/* idx[0 .. h) = the i in [0, n) with |v[i]| > 0.85, ascending; returns h (room n + 8). Either
   AS 241 branch is accurate at the seam, so the split need not match |q| <= 0.425 exactly. */
static int64_t ga_tails(const float *restrict v, int64_t n, int32_t *restrict idx,
                        const int32_t (*lut)[8]) {
    int64_t h = 0, i = 0;
#if defined(__AVX2__)
    const __m256 lim = _mm256_set1_ps(0.85f), abs = _mm256_castsi256_ps(_mm256_set1_epi32(0x7FFFFFFF));
    for (; i + 8 <= n; i += 8) {
        const __m256 x = _mm256_and_ps(_mm256_loadu_ps(v + i), abs);
        const int m = _mm256_movemask_ps(_mm256_cmp_ps(x, lim, _CMP_GT_OQ));
        const __m256i at = _mm256_loadu_si256((const __m256i *)lut[m]);
        _mm256_storeu_si256((__m256i *)(idx + h), _mm256_add_epi32(at, _mm256_set1_epi32((int32_t)i)));
        h += __builtin_popcount((unsigned)m);
    }
#else
    (void)lut;
#endif
    for (; i < n; ++i) {
        idx[h] = (int32_t)i;
        h += fabsf(v[i]) > 0.85f;
    }
    return h;
}

/* mutate_gaussian's z for n hit uniforms u (u < pm), in place: v = clamp(u (2 / pm) - 1) in
   float as torch computes it; erfinv(v) = ppnd((1 + v) / 2) / sqrt(2) in double, rounded to
   float (so correctly rounded, bar values within ~1e-16 of a float midpoint); times sqrt(2) in
   float. torch's CPU erfinv (MKL's VML, high accuracy) is 1 ulp off the correctly rounded float
   for ~0.03% of values. Scratch: v [n] float, tail [n + 8] int32, q [n] double. */
static void ga_normals(float *restrict u, int64_t n, float *restrict vb, int32_t *restrict tail,
                       double *restrict q, float mut_scale, float v_lo, float v_hi, float sqrt2,
                       const int32_t (*lut)[8]) {
    for (int64_t t = 0; t < n; ++t) {
        float v = u[t] * mut_scale - 1.0f;
        v = v < v_lo ? v_lo : (v > v_hi ? v_hi : v); /* torch.clamp (v is never NaN) */
        vb[t] = v;
        u[t] = (float)(ga_ppnd_central(0.5 * (double)v) * 0.70710678118654752440) * sqrt2;
    }
    const int64_t nt = ga_tails(vb, n, tail, lut);
    for (int64_t t = 0; t < nt; ++t) q[t] = ga_ppnd_tail(0.5 * (double)vb[tail[t]]) * 0.70710678118654752440;
    for (int64_t t = 0; t < nt; ++t) u[tail[t]] = (float)q[t] * sqrt2;
}

/* test helpers: keyed uniforms (index i0 ..) and mutation normals, for tests/test_ga_native.py */
void ga_hash_fill(float *u, int64_t seed, int64_t member, int64_t counter, int64_t i0, int64_t n) {
    ga_fill(u, ga_key(seed, member, counter), i0, n);
}

static void ga_lut_init(int32_t (*lut)[8]);

int ga_mutation_z(const float *u, float *z, int64_t n, float mut_scale, float v_lo, float v_hi,
                  float sqrt2) {
    char *b = (char *)malloc((size_t)(n + 8) * (sizeof(double) + 2 * sizeof(int32_t)) + 256 * 32);
    if (!b) return 1;
    int32_t(*lut)[8] = (int32_t(*)[8])b;
    ga_lut_init(lut);
    double *q = (double *)(b + 256 * 32);
    int32_t *tail = (int32_t *)(q + n + 8);
    memcpy(z, u, (size_t)n * sizeof(float));
    ga_normals(z, n, (float *)(tail + n + 8), tail, q, mut_scale, v_lo, v_hi, sqrt2,
               (const int32_t(*)[8])lut);
    free(b);
    return 0;
}

/* order[r] = the individual of rank r: fitness descending, ties by index (torch.sort stable) */
static void ga_rank(const double *restrict f, int64_t N, int64_t *restrict order,
                    int64_t *restrict tmp) {
    if (N <= GA_SORT_COUNT) {
        for (int64_t i = 0; i < N; ++i) {
            const double fi = f[i];
            int64_t r = 0;
            for (int64_t j = 0; j < i; ++j) r += f[j] >= fi;
            for (int64_t j = i + 1; j < N; ++j) r += f[j] > fi;
            order[r] = i;
        }
        return;
    }
    for (int64_t i = 0; i < N; ++i) order[i] = i; /* bottom-up merge sort, stable */
    int64_t *src = order, *dst = tmp;
    for (int64_t w = 1; w < N; w *= 2) {
        for (int64_t lo = 0; lo < N; lo += 2 * w) {
            int64_t mid = lo + w < N ? lo + w : N, hi = lo + 2 * w < N ? lo + 2 * w : N;
            int64_t i = lo, j = mid, o = lo;
            while (i < mid && j < hi) dst[o++] = f[src[j]] > f[src[i]] ? src[j++] : src[i++];
            while (i < mid) dst[o++] = src[i++];
            while (j < hi) dst[o++] = src[j++];
        }
        int64_t *t = src; src = dst; dst = t;
    }
    if (src != order) memcpy(order, src, (size_t)N * sizeof(int64_t));
}

/* lut[m] = the set bits of the 8-bit mask m, in order (the AVX2 stream compaction below) */
static void ga_lut_init(int32_t (*lut)[8]) {
    for (int m = 0; m < 256; ++m) {
        int c = 0;
        for (int b = 0; b < 8; ++b)
            if (m >> b & 1) lut[m][c++] = b;
        while (c < 8) lut[m][c++] = 0;
    }
}

/* idx[0 .. h) = the i in [0, n) with u[i] < pm, ascending, and uh[0 .. h) = those u[i];
   returns h (idx and uh have room for n + 8) */
static int64_t ga_hits(const float *restrict u, int64_t n, float pm, int32_t *restrict idx,
                       float *restrict uh, const int32_t (*lut)[8]) {
    int64_t h = 0, i = 0;
#if defined(__AVX2__)
    const __m256 pv = _mm256_set1_ps(pm);
    for (; i + 8 <= n; i += 8) {
        const __m256 x = _mm256_loadu_ps(u + i);
        const int m = _mm256_movemask_ps(_mm256_cmp_ps(x, pv, _CMP_LT_OQ));
        const __m256i at = _mm256_loadu_si256((const __m256i *)lut[m]);
        _mm256_storeu_si256((__m256i *)(idx + h), _mm256_add_epi32(at, _mm256_set1_epi32((int32_t)i)));
        _mm256_storeu_ps(uh + h, _mm256_permutevar8x32_ps(x, at));
        h += __builtin_popcount((unsigned)m);
    }
#else
    (void)lut;
#endif
    for (; i < n; ++i) { /* branch-free */
        idx[h] = (int32_t)i;
        uh[h] = u[i];
        h += u[i] < pm;
    }
    return h;
}

/* memcpy with non-temporal stores where 32-byte aligned (plain stores at the edges) */
static void ga_stream(void *dst, const void *src, int64_t bytes) {
    char *d = (char *)dst;
    const char *sp = (const char *)src;
#if defined(__AVX__)
    int64_t head = (int64_t)((32 - ((uintptr_t)d & 31)) & 31);
    if (head > bytes) head = bytes;
    memcpy(d, sp, (size_t)head);
    int64_t i = head;
    for (; i + 32 <= bytes; i += 32)
        _mm256_stream_si256((__m256i *)(d + i), _mm256_loadu_si256((const __m256i *)(sp + i)));
    memcpy(d + i, sp + i, (size_t)(bytes - i));
#else
    memcpy(d, sp, (size_t)bytes);
#endif
}

/* per-thread scratch: rank order and merge buffer [N], fitness [N], winners [2P], uniforms for
   selection / crossover, and per population the mutation uniforms [K L] and their hits */
typedef struct {
    int64_t *order, *tmp, *win;
    double *f, *q;
    void *child; /* [K, L] children, built here when streaming the output */
    float *u, *um, *uh, *vb;
    int32_t *hits, *tail;
    int32_t (*lut)[8];
    void *block;
} ga_scratch;

static int ga_scratch_alloc(ga_scratch *sc, const ga_job *j) {
    const int64_t N = j->N, L = j->L, K = N - j->elite, P = (K + 1) / 2, k = j->tsize;
    const int64_t nu = 2 * P * k > P + L ? 2 * P * k : P + L, KL = K * L;
    const size_t bytes = (size_t)(3 * N + 2 * P + 2 * KL + 4) * 8 + (size_t)(nu + 5 * KL + 32) * 4 + 256 * 8 * 4 + 64;
    char *m = (char *)malloc(bytes);
    if (!m) return 1;
    sc->block = m;
    sc->order = (int64_t *)m; m += N * 8;
    sc->tmp = (int64_t *)m; m += N * 8;
    sc->win = (int64_t *)m; m += 2 * P * 8;
    sc->f = (double *)m; m += N * 8;
    sc->q = (double *)m; m += KL * 8;
    sc->child = (void *)(((uintptr_t)m + 31) & ~(uintptr_t)31); m += KL * 8 + 32;
    sc->u = (float *)m; m += nu * 4;
    sc->um = (float *)m; m += KL * 4;
    sc->uh = (float *)m; m += (KL + 8) * 4;
    sc->vb = (float *)m; m += (KL + 8) * 4;
    sc->hits = (int32_t *)m; m += (KL + 8) * 4;
    sc->tail = (int32_t *)m; m += (KL + 8) * 4;
    sc->lut = (int32_t(*)[8])m;
    ga_lut_init(sc->lut);
    return 0;
}

static void ga_scratch_free(ga_scratch *sc) { free(sc->block); }

#define GA_T float
#define GA_U uint32_t
#define GA_EXP 0x7F800000u
#define GA_S f32
#include __FILE__
#undef GA_T
#undef GA_U
#undef GA_EXP
#undef GA_S

#define GA_T double
#define GA_U uint64_t
#define GA_EXP 0x7FF0000000000000ull
#define GA_S f64
#include __FILE__
#undef GA_T
#undef GA_U
#undef GA_EXP
#undef GA_S

#else /* ================================================= second pass: the type-generic body */

/* mutation (u < pm) of the K children rows x [K, L] in place, then the bounds; u [K, L] */
static void GA_CAT(ga_mutate, GA_S)(const ga_job *j, GA_T *restrict x, const float *restrict u,
                                    ga_scratch *sc) {
    const int64_t L = j->L, KL = (j->N - j->elite) * L;
    const GA_T *restrict sig = (const GA_T *)j->sigma;
    int32_t *restrict hits = sc->hits;
    float *restrict uh = sc->uh;
    if (j->pm > 0.0f) {
        const int32_t(*lut)[8] = (const int32_t(*)[8])sc->lut;
        const int64_t h = ga_hits(u, KL, j->pm, hits, uh, lut);
        ga_normals(uh, h, sc->vb, sc->tail, sc->q, j->mut_scale, j->v_lo, j->v_hi, j->sqrt2, lut);
        const double inv_l = 1.0 / (double)L;
        if (j->sigma_same && h > 0) { /* one sigma for every gene: no gene index needed */
            const GA_T s0 = sig[0];
            if (j->sigma_f32)
                for (int64_t t = 0; t < h; ++t) x[hits[t]] = x[hits[t]] + (GA_T)((float)s0 * uh[t]);
            else
                for (int64_t t = 0; t < h; ++t) x[hits[t]] = x[hits[t]] + s0 * (GA_T)uh[t];
        } else
        for (int64_t t = 0; t < h; ++t) {
            const int64_t i = hits[t];
            int64_t l = i - L * (int64_t)((double)i * inv_l); /* i mod L, off by at most one */
            l = l < 0 ? l + L : (l >= L ? l - L : l);
            const GA_T s = j->sigma_f32 ? (GA_T)((float)sig[l] * uh[t]) : sig[l] * (GA_T)uh[t];
            x[i] = x[i] + s;
        }
    }
    const GA_T *restrict lo = (const GA_T *)j->low, *restrict hi = (const GA_T *)j->high;
    /* torch.clamp's vector kernel: max(x, lo) keeps lo on ties, NaN propagates */
    for (int64_t r = 0; r < KL; r += L) {
        GA_T *restrict xr = x + r;
        if (lo && hi)
            for (int64_t l = 0; l < L; ++l) {
                const GA_T v = (xr[l] > lo[l] || xr[l] != xr[l]) ? xr[l] : lo[l];
                xr[l] = (v < hi[l] || v != v) ? v : hi[l];
            }
        else if (lo)
            for (int64_t l = 0; l < L; ++l) xr[l] = (xr[l] > lo[l] || xr[l] != xr[l]) ? xr[l] : lo[l];
        else if (hi)
            for (int64_t l = 0; l < L; ++l) xr[l] = (xr[l] < hi[l] || xr[l] != xr[l]) ? xr[l] : hi[l];
    }
}

/* whether a + gamma * 0 (b - a) == a and b - gamma * 0 (b - a) == b for every gene, whatever
   the sign of the zero: a, b nonzero and b - a finite (bit tests, so that the loop vectorises) */
static int GA_CAT(ga_blx_plain, GA_S)(const GA_T *restrict a, const GA_T *restrict b, int64_t L) {
    GA_U bad = 0;
    for (int64_t l = 0; l < L; ++l) {
        const GA_T w = b[l] - a[l];
        GA_U ua, ub, uw;
        memcpy(&ua, a + l, sizeof ua);
        memcpy(&ub, b + l, sizeof ub);
        memcpy(&uw, &w, sizeof uw);
        bad |= (GA_U)((GA_U)(ua << 1) == 0) | (GA_U)((GA_U)(ub << 1) == 0) | (GA_U)((uw & GA_EXP) == GA_EXP);
    }
    return bad == 0;
}

/* BLX-alpha children of one pair: c1 = a + d, c2 = b - d (c2 NULL: dropped) */
static void GA_CAT(ga_blx, GA_S)(const ga_job *j, const GA_T *restrict a, const GA_T *restrict b,
                                 GA_T *restrict c1, GA_T *restrict c2, const float *restrict u) {
    const int64_t L = j->L;
    const float s = j->blx_scale, t = j->blx_shift;
    if (c2)
        for (int64_t l = 0; l < L; ++l) {
            const GA_T d = (GA_T)(s * u[l] - t) * (b[l] - a[l]); /* gamma times do = 1 */
            c1[l] = a[l] + d;
            c2[l] = b[l] - d;
        }
    else
        for (int64_t l = 0; l < L; ++l) c1[l] = a[l] + (GA_T)(s * u[l] - t) * (b[l] - a[l]);
}

static void GA_CAT(ga_population, GA_S)(const ga_job *j, int64_t g, ga_scratch *sc) {
    const int64_t N = j->N, L = j->L, e = j->elite, K = N - e, P = (K + 1) / 2, k = j->tsize;
    const GA_T *genes = (const GA_T *)j->genes + g * N * L;
    GA_T *out = (GA_T *)j->out + g * N * L;
    /* streaming: build the children in cache-resident scratch, then write them (and the elites)
       with non-temporal stores, so the output's cache lines are never read for ownership */
    GA_T *kids = j->stream ? (GA_T *)sc->child - e * L : out; /* kids + e L: child 0 */
    const double *fit = j->fitness + g * N;
    const int keyed = j->u_sel == NULL;
    int64_t *order = sc->order, *win = sc->win;
    double *f = sc->f;
    uint64_t key[4] = {0, 0, 0, 0};
    if (keyed)
        for (int c = 0; c < 4; ++c) key[c] = ga_key(j->seed, j->members[g], j->counters[g] + c);

    /* 1. valid count and rank order */
    int64_t n = 0;
    for (int64_t i = 0; i < N; ++i) {
        const double v = fit[i];
        const int ok = v > -INFINITY; /* false for -inf and NaN */
        f[i] = ok ? v : -INFINITY;
        n += ok;
    }
    if (n == 0) n = N;
    ga_rank(f, N, order, sc->tmp);

    /* 2. tournaments */
    const float *us = keyed ? sc->u : j->u_sel + g * 2 * P * k;
    if (keyed) ga_fill(sc->u, key[0], 0, 2 * P * k);
    const float nf = (float)n;
    for (int64_t t = 0; t < 2 * P; ++t) {
        int64_t best = (int64_t)(us[t * k] * nf);
        for (int64_t c = 1; c < k; ++c) {
            const int64_t r = (int64_t)(us[t * k + c] * nf);
            best = r < best ? r : best;
        }
        win[t] = order[best < n - 1 ? best : n - 1];
    }

    /* 3. crossover, children straight into their output rows e .. N-1; 4. mutation */
    float *ud = sc->u, *ux = sc->u + P;
    if (keyed) ga_fill(ud, key[1], 0, P);
    else memcpy(ud, j->u_do + g * P, (size_t)P * sizeof(float));
    /* the next population's genes into L2 while this one computes, a slice per pair */
    const char *next = g + 1 < j->g1 ? (const char *)(genes + N * L) : NULL;
    const int64_t bytes = N * L * (int64_t)sizeof(GA_T), slice = (bytes / P + 63) & ~(int64_t)63;
    for (int64_t p = 0; p < P; ++p) {
#if defined(__SSE__)
        if (next)
            for (int64_t o = p * slice; o < (p + 1) * slice && o < bytes; o += 64)
                _mm_prefetch(next + o, _MM_HINT_T1);
#endif
        const GA_T *a = genes + win[p] * L, *b = genes + win[P + p] * L;
        GA_T *c1 = kids + (e + p) * L;
        GA_T *c2 = P + p < K ? kids + (e + P + p) * L : NULL;
        const int cross = ud[p] < j->pc;
        if (j->arith) {
            const float lam = cross ? (keyed ? ga_u1(key[2], p) : j->u_x[g * P + p]) : 1.0f;
            const GA_T la = (GA_T)lam, lb = (GA_T)(1.0f - lam);
            for (int64_t l = 0; l < L; ++l) c1[l] = la * a[l] + lb * b[l];
            if (c2)
                for (int64_t l = 0; l < L; ++l) c2[l] = lb * a[l] + la * b[l];
        } else if (cross) {
            const float *u = keyed ? ux : j->u_x + (g * P + p) * L;
            if (keyed) ga_fill(ux, key[2], p * L, L);
            GA_CAT(ga_blx, GA_S)(j, a, b, c1, c2, u);
        } else {
            /* gamma = (...) * 0: c1 = a + (+-0) (b - a) is a, unless a or b is 0 or b - a is not
               finite (then the sign of the zero shows): only those genes need their factor */
            const int plain = GA_CAT(ga_blx_plain, GA_S)(a, b, L);
            memcpy(c1, a, (size_t)L * sizeof(GA_T));
            if (c2) memcpy(c2, b, (size_t)L * sizeof(GA_T));
            if (!plain)
                for (int64_t l = 0; l < L; ++l) {
                    const GA_T w = b[l] - a[l];
                    if ((a[l] != 0) & (b[l] != 0) & (w - w == 0)) continue;
                    const float u = keyed ? ga_u1(key[2], p * L + l) : j->u_x[(g * P + p) * L + l];
                    const GA_T d = (GA_T)((j->blx_scale * u - j->blx_shift) * 0.0f) * w;
                    c1[l] = a[l] + d;
                    if (c2) c2[l] = b[l] - d;
                }
        }
    }
    const float *um = keyed ? sc->um : j->u_mut + g * K * L;
    if (keyed) ga_fill(sc->um, key[3], 0, K * L);
    GA_CAT(ga_mutate, GA_S)(j, kids + e * L, um, sc);
    if (j->stream) ga_stream(out + e * L, kids + e * L, K * L * (int64_t)sizeof(GA_T));

    /* 5. elites */
    for (int64_t r = 0; r < e; ++r) {
        if (j->stream) ga_stream(out + r * L, genes + order[r] * L, L * (int64_t)sizeof(GA_T));
        else memcpy(out + r * L, genes + order[r] * L, (size_t)L * sizeof(GA_T));
    }
}

/* the first non-finite gene of population g (flat index into genes), or -1 */
static int64_t GA_CAT(ga_first_bad, GA_S)(const ga_job *j, int64_t g) {
    const int64_t n = j->N * j->L;
    const GA_T *x = (const GA_T *)j->genes + g * n;
    GA_U bad = 0;
    for (int64_t i = 0; i < n; ++i) { /* exponent all ones: NaN or +-inf */
        GA_U b;
        memcpy(&b, x + i, sizeof b);
        bad |= (GA_U)((b & GA_EXP) == GA_EXP);
    }
    if (!bad) return -1;
    for (int64_t i = 0; i < n; ++i)
        if (!(x[i] - x[i] == 0)) return g * n + i;
    return -1;
}

int GA_CAT(ga_offspring, GA_S)(const ga_job *j) {
    ga_scratch sc;
    if (ga_scratch_alloc(&sc, j)) return 1;
    *j->bad = -1;
    for (int64_t g = j->g0; g < j->g1; ++g) {
        if (j->check_finite && *j->bad < 0) *j->bad = GA_CAT(ga_first_bad, GA_S)(j, g);
        GA_CAT(ga_population, GA_S)(j, g, &sc);
    }
#if defined(__SSE2__)
    if (j->stream) _mm_sfence(); /* the non-temporal stores are visible before we return */
#endif
    ga_scratch_free(&sc);
    return 0;
}

#endif
