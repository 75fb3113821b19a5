/*
 * Fuzzy controller inference, fused, for the "native" CPU backend of fuzzyrl.fuzzy.kernel
 * (native.py compiles this file on first use and calls it through ctypes). Inference only: no
 * gradients.
 *
 * Two functions are exported, one per scalar type, from one type-generic body (the file
 * includes itself once per type, as fuzzyrl/art/fuzzy_art_kernel.c does):
 *
 *     int fz_infer_f32(const float *x, const fz_job *job);
 *     int fz_infer_f64(const double *x, const fz_job *job);
 *
 * The controller is the packed layout of kernel.py (the Warp kernel reads the same one): an
 * int32 array ``ip`` (a header of sizes and offsets, the rule antecedents, gaussian flags,
 * per-member set tables and centroid plan orders) and a float array ``fp`` of the scalar type
 * (rule weights, defaults, then per member the edge coefficients, gaussian parameters, rule
 * consequents, set values and centroid plan coefficients). The maths is the Warp kernel's and
 * fuzzyrl.fuzzy.inference's: memberships, min/product t-norm, then weighted average, singleton
 * COA or the exact centroid.
 *
 * Shapes: x [P * n_per, I] (P population members, n_per samples each, member-major), out
 * [P * n_per, O], fired [P * n_per] int32. Samples start .. end - 1 are computed (callers may
 * split a batch over threads), in blocks of ``block`` samples of one member: each stage is a
 * loop over the block's samples with the set / rule / output loops outside it, so the compiler
 * vectorises it (structure of arrays in ``scratch``). scratch: NULL (allocated here) or
 * fz_scratch_len(ip, block) elements of the scalar type. Returns 0, or 1 when the scratch
 * could not be allocated.
 *
 * A sample with a NaN or +-inf input fires nothing (fired 0, the default output), as in the
 * module: its inputs are evaluated at 0 and its total strength set to 0. Compiled with
 * -fno-trapping-math (no traps are enabled, so no result changes), which lets GCC turn the
 * compares below into vector min/max.
 */
#ifndef FZ_T /* ========================================== first pass: headers, instantiations */

#include <math.h>
#include <stdint.h>
#include <stdlib.h>

/* header fields of ip (kernel.py's _H_* constants) */
enum {
    H_IN, H_SETS, H_RULES, H_OUT, H_TERMS, H_SLOTS, H_INT, H_LINES, H_MODE, H_MIN,
    H_ANT, H_GAUSS, H_IBLOCK, H_ISTRIDE, H_TABLE, H_ORDER,
    H_RW, H_DEF, H_FBLOCK, H_FSTRIDE,
    H_EA, H_ESR, H_ECR, H_ED, H_ESF, H_ECF, H_GM, H_GS, H_Y, H_VAL, H_PLAN
};

typedef struct {
    const int32_t *ip;  /* packed ints */
    const void *fp;     /* packed floats, of the function's scalar type */
    void *out;          /* [P * n_per, O] */
    int32_t *fired;     /* [P * n_per], or NULL */
    void *scratch;      /* fz_scratch_len(ip, block) scalars, or NULL */
    int64_t n_per;      /* samples per population member */
    int64_t start, end; /* the samples to compute */
    int64_t block;      /* samples per block (>= 1) */
} fz_job;

/* scratch scalars one call needs: x, memberships, strengths, total, heights, num, den, run,
   finite */
int64_t fz_scratch_len(const int32_t *ip, int64_t block) {
    int64_t rows = 1 + (int64_t)ip[H_IN] * ip[H_SETS] + ip[H_RULES] + 1
                   + (int64_t)ip[H_OUT] * ip[H_TERMS] + 4;
    return rows * block;
}

#define FZ_CAT_(a, b) a##_##b
#define FZ_CAT(a, b) FZ_CAT_(a, b)

#define FZ_T float
#define FZ_S f32
#define FZ_EXP expf
#include __FILE__
#undef FZ_T
#undef FZ_S
#undef FZ_EXP

#define FZ_T double
#define FZ_S f64
#define FZ_EXP exp
#include __FILE__
#undef FZ_T
#undef FZ_S
#undef FZ_EXP

#else /* ============================================ second pass: the body, for one FZ_T */

#define T FZ_T
#define NAME(n) FZ_CAT(n, FZ_S)

/* min / max / clamp as compares, so they vectorise (minps / maxps) */
static inline T NAME(mn)(T a, T b) { return a < b ? a : b; }
static inline T NAME(mx)(T a, T b) { return a > b ? a : b; }
static inline T NAME(unit)(T v) { return NAME(mn)(NAME(mx)(v, (T)0), (T)1); }

/* area / moment of a centroid-plan line below clip level t (inference.CentroidPlan) */
static inline T NAME(level)(T t, T lo, T inv, T du, T a1, T a2) {
    T f = NAME(unit)((t - lo) * inv);
    return du * NAME(mn)(t, lo) + f * (a1 + a2 * f);
}
static inline T NAME(moment)(T t, T lo, T inv, T m0, T c1, T c2, T c3) {
    T f = NAME(unit)((t - lo) * inv);
    return m0 * NAME(mn)(t, lo) + f * (c1 + f * (c2 + c3 * f));
}

/* one block: samples g0 .. g0 + nb - 1, all of member p */
static void NAME(block)(const T *restrict x, const int32_t *restrict ip, const T *restrict fp,
                        T *restrict out, int32_t *restrict fired, T *restrict sc, int64_t S,
                        int64_t p, int64_t g0, int64_t nb) {
    const int64_t n_in = ip[H_IN], n_sets = ip[H_SETS], n_rules = ip[H_RULES];
    const int64_t n_out = ip[H_OUT], n_terms = ip[H_TERMS], mode = ip[H_MODE];
    const int64_t n_mu = n_in * n_sets;
    const T *fb = fp + ip[H_FBLOCK] + p * (int64_t)ip[H_FSTRIDE];
    const int32_t *ib = ip + ip[H_IBLOCK] + p * (int64_t)ip[H_ISTRIDE];
    const int32_t *ant = ip + ip[H_ANT], *gauss = ip + ip[H_GAUSS];
    const T *rw = fp + ip[H_RW], *dflt = fp + ip[H_DEF];
    T *xi = sc, *mu = xi + S, *w = mu + n_mu * S, *tot = w + n_rules * S;
    T *h = tot + S, *num = h + n_out * n_terms * S, *den = num + S, *run = den + S, *fin = run + S;
    const T *x0 = x + g0 * n_in;

    /* memberships mu[k][s], k = i * M + m; a non-finite input (v - v is NaN) reads as 0 */
    for (int64_t s = 0; s < nb; s++) fin[s] = 1;
    for (int64_t i = 0; i < n_in; i++) {
        for (int64_t s = 0; s < nb; s++) {
            const T v = x0[s * n_in + i];
            const int ok = v - v == (T)0;
            xi[s] = ok ? v : (T)0;
            fin[s] = ok ? fin[s] : (T)0;
        }
        for (int64_t m = 0; m < n_sets; m++) {
            const int64_t k = i * n_sets + m;
            T *restrict mk = mu + k * S;
            if (gauss[k]) {
                const T mean = fb[ip[H_GM] + k], sig = fb[ip[H_GS] + k];
                for (int64_t s = 0; s < nb; s++) {
                    T z = (xi[s] - mean) / sig;
                    mk[s] = FZ_EXP((T)-0.5 * z * z);
                }
            } else {
                const T a = fb[ip[H_EA] + k], sr = fb[ip[H_ESR] + k], cr = fb[ip[H_ECR] + k];
                const T d = fb[ip[H_ED] + k], sf = fb[ip[H_ESF] + k], cf = fb[ip[H_ECF] + k];
                for (int64_t s = 0; s < nb; s++) {
                    T rise = cr + (xi[s] - a) * sr;
                    T fall = cf + (d - xi[s]) * sf;
                    mk[s] = NAME(unit)(NAME(mn)(rise, fall));
                }
            }
        }
    }
    /* rule strengths w[r][s] and their total */
    const int use_min = ip[H_MIN] == 1;
    for (int64_t s = 0; s < nb; s++) tot[s] = 0;
    for (int64_t r = 0; r < n_rules; r++) {
        T *restrict wr = w + r * S;
        for (int64_t s = 0; s < nb; s++) wr[s] = 1;
        for (int64_t i = 0; i < n_in; i++) {
            const int32_t j = ant[r * n_in + i];
            if (j < 0) continue;
            const T *restrict v = mu + (i * n_sets + j) * S;
            if (use_min)
                for (int64_t s = 0; s < nb; s++) wr[s] = NAME(mn)(wr[s], v[s]);
            else
                for (int64_t s = 0; s < nb; s++) wr[s] = wr[s] * v[s];
        }
        const T wt = rw[r];
        for (int64_t s = 0; s < nb; s++) {
            wr[s] = wr[s] * wt;
            tot[s] += wr[s];
        }
    }
    for (int64_t s = 0; s < nb; s++) tot[s] = fin[s] != 0 ? tot[s] : (T)0; /* fires nothing */
    if (fired)
        for (int64_t s = 0; s < nb; s++) fired[g0 + s] = tot[s] > 0;
    T *o0 = out + g0 * n_out;
    if (mode == 0) { /* weighted average of the rules' consequents */
        const T *y = fb + ip[H_Y];
        for (int64_t o = 0; o < n_out; o++) {
            for (int64_t s = 0; s < nb; s++) num[s] = 0;
            for (int64_t r = 0; r < n_rules; r++) {
                const T yr = y[r * n_out + o], *restrict wr = w + r * S;
                for (int64_t s = 0; s < nb; s++) num[s] += wr[s] * yr;
            }
            const T dv = dflt[o];
            for (int64_t s = 0; s < nb; s++) {
                const int ok = tot[s] > 0;
                o0[s * n_out + o] = ok ? num[s] / (ok ? tot[s] : (T)1) : dv;
            }
        }
        return;
    }
    /* heights of the output sets: h[o, k][s] = max of the rules concluding in the set */
    const int64_t n_slots = ip[H_SLOTS];
    const int32_t *table = ib + ip[H_TABLE];
    for (int64_t ok = 0; ok < n_out * n_terms; ok++) {
        T *restrict hk = h + ok * S;
        for (int64_t s = 0; s < nb; s++) hk[s] = 0;
        for (int64_t sl = 0; sl < n_slots; sl++) {
            const int32_t r = table[ok * n_slots + sl];
            if (r < 0) continue;
            const T *restrict wr = w + r * S;
            for (int64_t s = 0; s < nb; s++) hk[s] = NAME(mx)(hk[s], wr[s]);
        }
    }
    const int64_t n_int = ip[H_INT], n_lines = ip[H_LINES];
    const int64_t n_plan = n_out * n_int * n_lines;
    const int32_t *order = ib + ip[H_ORDER];
    const T *plan = fb + ip[H_PLAN], *val = fb + ip[H_VAL];
    for (int64_t o = 0; o < n_out; o++) {
        for (int64_t s = 0; s < nb; s++) num[s] = den[s] = 0;
        if (mode == 1) { /* singleton centre of area */
            for (int64_t k = 0; k < n_terms; k++) {
                const T v = val[o * n_terms + k], *restrict hk = h + (o * n_terms + k) * S;
                for (int64_t s = 0; s < nb; s++) {
                    num[s] += hk[s] * v;
                    den[s] += hk[s];
                }
            }
        } else { /* exact centroid: the level integrals of each interval's lines, high to low */
            for (int64_t j = 0; j < n_int; j++) {
                for (int64_t s = 0; s < nb; s++) run[s] = 0;
                for (int64_t l = 0; l < n_lines; l++) {
                    const int64_t q = (o * n_int + j) * n_lines + l;
                    const T *restrict hk = h + (o * n_terms + order[q]) * S;
                    const T lo = plan[q], inv = plan[n_plan + q], du = plan[2 * n_plan + q];
                    const T a1 = plan[3 * n_plan + q], a2 = plan[4 * n_plan + q];
                    const T m0 = plan[5 * n_plan + q], c1 = plan[6 * n_plan + q];
                    const T c2 = plan[7 * n_plan + q], c3 = plan[8 * n_plan + q];
                    for (int64_t s = 0; s < nb; s++) {
                        const T old = run[s], nw = NAME(mx)(old, hk[s]);
                        den[s] += NAME(level)(nw, lo, inv, du, a1, a2) - NAME(level)(old, lo, inv, du, a1, a2);
                        num[s] += NAME(moment)(nw, lo, inv, m0, c1, c2, c3)
                                  - NAME(moment)(old, lo, inv, m0, c1, c2, c3);
                        run[s] = nw;
                    }
                }
            }
        }
        const T dv = dflt[o];
        for (int64_t s = 0; s < nb; s++) {
            const int ok = den[s] > 0 && tot[s] > 0;
            o0[s * n_out + o] = ok ? num[s] / (ok ? den[s] : (T)1) : dv;
        }
    }
}

int NAME(fz_infer)(const T *x, const fz_job *job) {
    const int32_t *ip = job->ip;
    const int64_t S = job->block > 0 ? job->block : 1, n_per = job->n_per;
    T *sc = (T *)job->scratch;
    T *owned = NULL;
    if (job->end <= job->start || n_per <= 0) return 0;
    if (!sc) {
        owned = sc = (T *)malloc(sizeof(T) * (size_t)fz_scratch_len(ip, S));
        if (!sc) return 1;
    }
    for (int64_t g = job->start; g < job->end;) {
        const int64_t p = g / n_per;
        int64_t stop = (p + 1) * n_per;
        if (stop > job->end) stop = job->end;
        if (stop > g + S) stop = g + S;
        NAME(block)(x, ip, (const T *)job->fp, (T *)job->out, job->fired, sc, S, p, g, stop - g);
        g = stop;
    }
    free(owned);
    return 0;
}

#undef T
#undef NAME
#endif
