/*
 * rotor_fmu.c -- FMI 2.0 Co-Simulation shell of the rotor-cosim plant.
 *
 * One hand-written file: the model's dimensions (bearings NB, actuators NA) and every value
 * reference come from rotor_fmu_model.h, generated from fmu_export/variables.py; everything else
 * model-specific (matrices, modal basis, equilibria, critical mode) is read at instantiation from
 * resources/plant.bin, written by fmu_export.build.  No global state: every instance owns its data,
 * work arrays and logger.
 *
 * Model (paper Eqs. 1-10): M x'' + (C + Omega G) x' + K x = f_bearing + f_control + f_gravity,
 * short-bearing film forces (Eqs. 5-7) on the journal-minus-foundation motion (Eq. 6) acting +f
 * on the journal and -f on the foundation mass (nothing for a bearing on rigid ground), and the
 * control force gamma_a u_yf^3 + F_c,a on the horizontal DOF of each actuated foundation (Eq. 10).
 *
 * Integration: the state is w = w_k + V_k z, with V_k the real block-modal basis of the
 * linearization at a basis speed Omega_k, so the linear part is block diagonal (2x2 blocks).
 * The vector field evaluated in z is exact for any Omega, gamma and input:
 *
 *   z' = Lambda z + U (g(y) - J_k (y - y_k)) + e + (Omega - Omega_k) Ug Rv z,   y = y_k + C z.
 *
 * Each internal step is one step of the L-stable Rosenbrock-W method ROS34PW2 (Rang & Angermann
 * 2005, order 3, 4 stages, embedded order 2) with W = I/(h gamma) - Lambda - U dJ C, where
 * dJ = dg/dy(y_j) - J_k is the change of the NG x NY bearing/control tangent, taken at y_j = y_n every
 * tangent_reuse (default 4) full-size steps and at every halved step.  W^-1 is applied with the
 * Woodbury identity: block-diagonal solve plus an NG x NG capacitance system, factored once per tangent.
 * y_j is part of the FMU state, so a rolled-back instance repeats its trajectory bit for bit.
 * The gyroscopic term off a basis speed is left out of W (a W-method keeps its order with any W).
 * Hot kernels are compiled twice (target_clones: x86-64-v3 = AVX2 + FMA, and the baseline) and the
 * loader picks the one the CPU supports, so one binary is both portable and fast.
 */
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC optimize("no-math-errno")
#endif

#include <ctype.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "rotor_fmu_model.h" /* NB, NA, NY, NG, NOUT and the value references */

#if defined(__GNUC__) && defined(__x86_64__) && defined(__linux__) && !defined(ROTOR_NO_CLONES)
#define HOT __attribute__((target_clones("arch=x86-64-v3", "default")))
#else
#define HOT
#endif
#if defined(__GNUC__)
#define INLINE static inline __attribute__((always_inline))
#else
#define INLINE static inline
#endif

#if NA > 0
#define NA_ NA    /* array length for the actuators (at least 1) */
#else
#define NA_ 1
#endif
#define NSTAGE 4
#define TANGENT_REUSE_DEFAULT 4  /* base steps per bearing tangent in W (parameter tangent_reuse) */
#define TANGENT_REUSE_MAX 64
#define JMAX 12   /* up to 2^12 internal steps per base step */
#define PI_ 3.14159265358979323846
#define DATA_FILE "plant.bin"
#define DATA_MAGIC "ROTORFMU"
#define DATA_VERSION 2u
#define STATE_MAGIC 0x52435354u /* "RCST" */
#define STATE_VERSION 3u
#define MSG_LEN 1024

enum { LOG_EVENTS = 1, LOG_WARNING = 2, LOG_ERROR = 4, LOG_ALL = 8 };
enum { PH_INSTANTIATED, PH_INIT, PH_STEP, PH_TERMINATED, PH_ERROR };

/* ---------------------------------------------------------------------------------------- */
/* model data                                                                               */
/* ---------------------------------------------------------------------------------------- */
typedef struct {
    double speed;
    const double *w_eq, *blocks, *V, *Vinv, *Ut, *C, *y_eq, *O, *o_eq, *e, *J, *Ugt, *Rv;
    const double *mode_re, *mode_im;
} Basis;

typedef struct {
    int n_dof, ns, n_basis, n_rot;
    int jdof[NB][2], fdof[NB][2], adof[NA_]; /* fdof -1: rigid ground; adof: foundation y of actuator a */
    double clearance; /* bearing 1's c_r (the reported clearance and the error scale) */
    double clear[NB], force_scale[NB], omega_nominal, omega_w, gamma0[NA_];
    const double *K, *fg;
    Basis *basis;
    double *buf;
    char guid[65];
} ModelData;

typedef struct {
    double time, t_start, omega, fc[NA_], gamma[NA_];
    double amp, phase, max_step, tol, climit;
    int init_mode, adaptive, k, level, contact, substeps, phase_state, initialized, init_dirty;
    int reuse, jage;  /* tangent_reuse; step attempts since the bearing tangent was taken at yj */
    double yj[NY];    /* the bearing coordinates at which the tangent in W was taken */
    double *z, *x0, *v0;
} State;

typedef struct {
    int valid;
    double h;
    double *D;  /* 4 x nb: (I/(h gamma) - Lambda)^-1 by blocks (d00, d01, d10, d11) */
    double *DL; /* 4 x nb: D Lambda */
    double *De; /* ns: D e */
    double *Pt; /* NG x ns: D U, one row per force */
    double *Pg; /* n_rot x ns: D Ug, one row per rotational velocity */
    double *E;  /* NY x NG: C D U */
} Level;

typedef struct {
    ModelData md;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
    char *name;
    int logging_on;
    unsigned categories;
    State s;
    Level lev[JMAX + 1];
    double lev_hb;
    int lev_k;
    double ra[NSTAGE][NSTAGE], rc[NSTAGE][NSTAGE], rm[NSTAGE], rme[NSTAGE], rgam;
    double *u[NSTAGE], *du[NSTAGE], *ru[NSTAGE], *zs, *sv, *rz, *rzs, *znew, *wfull, *wn, *wnn;
    int *piv;
    double cu[NSTAGE][NY];
    int out_valid;
    /* Kc^-1 dJ of the tangent at s.yj for level m6_L at (m6_om, m6_gam): a cache, rebuilt from the state */
    double m6[NG * NY], m6_om, m6_gam[NA_];
    const Level *m6_L;
    int m6_valid;
    double out[NOUT], yout[NY], eps[NB], fb[2 * NB], fctl[NA_];
} Instance;

/* ---------------------------------------------------------------------------------------- */
/* logging                                                                                  */
/* ---------------------------------------------------------------------------------------- */
static void logmsg(Instance *in, fmi2Status st, unsigned cat, const char *fmt, ...)
{
    char buf[MSG_LEN];
    const char *cname;
    va_list ap;
    size_t i;
    int always = (st == fmi2Error || st == fmi2Fatal);
    if (!in || !in->logger) return;
    if (!always && !(in->logging_on && (in->categories & (cat | LOG_ALL)))) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    for (i = 0; buf[i]; i++)
        if (buf[i] == '%') buf[i] = '#'; /* the logger is variadic: no format characters */
    cname = cat == LOG_EVENTS ? "logEvents" : cat == LOG_WARNING ? "logStatusWarning"
          : cat == LOG_ERROR ? "logStatusError" : "logAll";
    in->logger(in->env, in->name, st, cname, buf);
}

#define FAIL(in, ...) (logmsg((in), fmi2Error, LOG_ERROR, __VA_ARGS__), fmi2Error)

/* ---------------------------------------------------------------------------------------- */
/* resources                                                                                */
/* ---------------------------------------------------------------------------------------- */
static int hexval(int c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* file:///a%20b/resources -> /a b/resources (plain paths pass through) */
static char *uri_to_path(const char *uri)
{
    const char *p = uri;
    char *out, *o;
    if (strncmp(p, "file://", 7) == 0) {
        p += 7;
        if (strncmp(p, "localhost/", 10) == 0) p += 9;
    } else if (strncmp(p, "file:", 5) == 0) {
        p += 5;
    }
#if defined(_WIN32)
    if (p[0] == '/' && isalpha((unsigned char)p[1]) && p[2] == ':') p++;
#endif
    out = (char *)malloc(strlen(p) + 1);
    if (!out) return NULL;
    for (o = out; *p; p++) {
        if (p[0] == '%' && hexval(p[1]) >= 0 && hexval(p[2]) >= 0) {
            *o++ = (char)(hexval(p[1]) * 16 + hexval(p[2]));
            p += 2;
        } else {
            *o++ = *p;
        }
    }
    *o = '\0';
    return out;
}

static size_t basis_doubles(int ns, int nr)
{
    return 1 + (size_t)ns * 3 + 2 * (size_t)ns * ns + (size_t)NG * ns + (size_t)NY * ns + NY
         + (size_t)NOUT * ns + NOUT + ns + NG * NY + 2 * (size_t)nr * ns + 2 * (size_t)ns;
}

static int load_data(Instance *in, const char *resource_uri, const char *guid)
{
    ModelData *md = &in->md;
    char *dir = uri_to_path(resource_uri ? resource_uri : "");
    char *path;
    FILE *fp;
    unsigned char head[112];
    int32_t iv[9], maps[4 * NB + NA_];
    uint32_t version;
    size_t nd, got;
    long size;
    int b, n, ns, nr;
    const double *p;
    if (!dir) return 0;
    path = (char *)malloc(strlen(dir) + strlen(DATA_FILE) + 2);
    if (!path) { free(dir); return 0; }
    sprintf(path, "%s%s%s", dir, (dir[0] && dir[strlen(dir) - 1] == '/') ? "" : "/", DATA_FILE);
    free(dir);
    fp = fopen(path, "rb");
    if (!fp) {
        logmsg(in, fmi2Error, LOG_ERROR, "cannot open the model data file %s", path);
        free(path);
        return 0;
    }
    if (fread(head, 1, sizeof head, fp) != sizeof head || memcmp(head, DATA_MAGIC, 8) != 0) {
        logmsg(in, fmi2Error, LOG_ERROR, "%s is not a rotor-cosim model data file", path);
        fclose(fp); free(path);
        return 0;
    }
    memcpy(&version, head + 8, 4);
    memcpy(iv, head + 12, sizeof iv);
    memcpy(md->guid, head + 48, 64);
    md->guid[64] = '\0';
    if (version != DATA_VERSION || iv[4] != NY || iv[5] != NG || iv[6] != NOUT || iv[7] != NB || iv[8] != NA) {
        logmsg(in, fmi2Error, LOG_ERROR, "%s: unsupported data layout (version %u)", path, (unsigned)version);
        fclose(fp); free(path);
        return 0;
    }
    if (guid && strcmp(guid, md->guid) != 0) {
        logmsg(in, fmi2Error, LOG_ERROR, "GUID mismatch: the importer passed %s but %s holds %s "
               "(stale or mixed FMU files)", guid, path, md->guid);
        fclose(fp); free(path);
        return 0;
    }
    md->n_dof = n = iv[0];
    md->ns = ns = iv[1];
    md->n_basis = iv[2];
    md->n_rot = nr = iv[3];
    if (fread(maps, sizeof(int32_t), 4 * NB + NA, fp) != (size_t)(4 * NB + NA)) {
        logmsg(in, fmi2Error, LOG_ERROR, "%s: truncated DOF maps", path);
        fclose(fp); free(path);
        return 0;
    }
    if (n <= 0 || ns != 2 * n || md->n_basis <= 0 || nr < 0 || nr > n) {
        logmsg(in, fmi2Error, LOG_ERROR, "%s: inconsistent dimensions", path);
        fclose(fp); free(path);
        return 0;
    }
    for (b = 0; b < 2 * NB; b++) {
        md->jdof[b / 2][b % 2] = maps[b];
        md->fdof[b / 2][b % 2] = maps[2 * NB + b];
        if (maps[b] < 0 || maps[b] >= n || maps[2 * NB + b] < -1 || maps[2 * NB + b] >= n) {
            logmsg(in, fmi2Error, LOG_ERROR, "%s: DOF map out of range", path);
            fclose(fp); free(path);
            return 0;
        }
    }
    for (b = 0; b < NA; b++) {
        md->adof[b] = maps[4 * NB + b];
        if (maps[4 * NB + b] < 0 || maps[4 * NB + b] >= n) {
            logmsg(in, fmi2Error, LOG_ERROR, "%s: actuator DOF out of range", path);
            fclose(fp); free(path);
            return 0;
        }
    }
    nd = 3 + NA + 2 * NB + (size_t)n * n + n + (size_t)md->n_basis * basis_doubles(ns, nr);
    fseek(fp, 0, SEEK_END);
    size = ftell(fp);
    if (size < 0 || (size_t)size != sizeof head + sizeof(int32_t) * (4 * NB + NA) + nd * sizeof(double)) {
        logmsg(in, fmi2Error, LOG_ERROR, "%s: truncated or oversized (%ld bytes)", path, size);
        fclose(fp); free(path);
        return 0;
    }
    fseek(fp, (long)(sizeof head + sizeof(int32_t) * (4 * NB + NA)), SEEK_SET);
    md->buf = (double *)malloc(nd * sizeof(double));
    md->basis = (Basis *)calloc((size_t)md->n_basis, sizeof(Basis));
    if (!md->buf || !md->basis) {
        fclose(fp); free(path);
        return 0;
    }
    got = fread(md->buf, sizeof(double), nd, fp);
    fclose(fp);
    if (got != nd || md->buf[0] != 1.0) {
        logmsg(in, fmi2Error, LOG_ERROR, "%s: unreadable (wrong byte order?)", path);
        free(path);
        return 0;
    }
    free(path);
    p = md->buf + 1;
    md->omega_nominal = *p++;
    md->omega_w = *p++;
    for (b = 0; b < NA; b++) md->gamma0[b] = *p++;
    for (b = 0; b < NB; b++) md->clear[b] = *p++;
    for (b = 0; b < NB; b++) md->force_scale[b] = *p++;
    md->clearance = md->clear[0];
    md->K = p; p += (size_t)n * n;
    md->fg = p; p += n;
    for (b = 0; b < md->n_basis; b++) {
        Basis *B = &md->basis[b];
        B->speed = *p++;
        B->w_eq = p; p += ns;
        B->blocks = p; p += 2 * (size_t)ns;
        B->V = p; p += (size_t)ns * ns;
        B->Vinv = p; p += (size_t)ns * ns;
        B->Ut = p; p += (size_t)NG * ns;
        B->C = p; p += (size_t)NY * ns;
        B->y_eq = p; p += NY;
        B->O = p; p += (size_t)NOUT * ns;
        B->o_eq = p; p += NOUT;
        B->e = p; p += ns;
        B->J = p; p += NG * NY;
        B->Ugt = p; p += (size_t)nr * ns;
        B->Rv = p; p += (size_t)nr * ns;
        B->mode_re = p; p += ns;
        B->mode_im = p; p += ns;
    }
    return 1;
}

/* ---------------------------------------------------------------------------------------- */
/* small dense linear algebra                                                               */
/* ---------------------------------------------------------------------------------------- */
/* LU with partial pivoting of the n x n row-major a; returns 0 if singular */
static int lu_factor(double *a, int n, int *piv)
{
    int i, j, k, p;
    for (k = 0; k < n; k++) {
        double big = fabs(a[k * n + k]);
        p = k;
        for (i = k + 1; i < n; i++)
            if (fabs(a[i * n + k]) > big) { big = fabs(a[i * n + k]); p = i; }
        piv[k] = p;
        if (!(big > 0.0) || !isfinite(big)) return 0;
        if (p != k)
            for (j = 0; j < n; j++) { double t = a[k * n + j]; a[k * n + j] = a[p * n + j]; a[p * n + j] = t; }
        for (i = k + 1; i < n; i++) {
            double f = a[i * n + k] / a[k * n + k];
            a[i * n + k] = f;
            for (j = k + 1; j < n; j++) a[i * n + j] -= f * a[k * n + j];
        }
    }
    return 1;
}

static void lu_solve(const double *a, int n, const int *piv, double *b)
{
    int i, j;
    for (i = 0; i < n; i++) {
        double t;
        if (piv[i] != i) { t = b[i]; b[i] = b[piv[i]]; b[piv[i]] = t; }
        for (j = 0; j < i; j++) b[i] -= a[i * n + j] * b[j];
    }
    for (i = n - 1; i >= 0; i--) {
        for (j = i + 1; j < n; j++) b[i] -= a[i * n + j] * b[j];
        b[i] /= a[i * n + i];
    }
}

/* inverse of the small n x n (n <= NG) row-major a by Gauss-Jordan with partial pivoting;
   returns 0 if singular. Independent row updates: short latency chains (no triangular solves) */
INLINE int invert_small(const double *a, int n, double *inv)
{
    double w[NG][2 * NG];
    int i, j, k, p;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) { w[i][j] = a[i * n + j]; w[i][n + j] = (i == j) ? 1.0 : 0.0; }
    for (k = 0; k < n; k++) {
        double big = fabs(w[k][k]), f;
        p = k;
        for (i = k + 1; i < n; i++)
            if (fabs(w[i][k]) > big) { big = fabs(w[i][k]); p = i; }
        if (!(big > 0.0) || !isfinite(big)) return 0;
        if (p != k)
            for (j = 0; j < 2 * n; j++) { double t = w[k][j]; w[k][j] = w[p][j]; w[p][j] = t; }
        f = 1.0 / w[k][k];
        for (j = 0; j < 2 * n; j++) w[k][j] *= f;
        for (i = 0; i < n; i++) {
            double m;
            if (i == k) continue;
            m = w[i][k];
            for (j = 0; j < 2 * n; j++) w[i][j] -= m * w[k][j];
        }
    }
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) inv[i * n + j] = w[i][n + j];
    return 1;
}

INLINE double dot(const double *a, const double *b, int n)
{
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    int i = 0;
    for (; i + 4 <= n; i += 4) {
        s0 += a[i] * b[i];
        s1 += a[i + 1] * b[i + 1];
        s2 += a[i + 2] * b[i + 2];
        s3 += a[i + 3] * b[i + 3];
    }
    for (; i < n; i++) s0 += a[i] * b[i];
    return (s0 + s1) + (s2 + s3);
}

INLINE void axpy(double *y, double a, const double *x, int n)
{
    int i;
    for (i = 0; i < n; i++) y[i] += a * x[i];
}

/* y[k] = sum_i M[k][i] x[i] for k < m (M row-major m x n): four rows share each load of x */
#if defined(__GNUC__)
#if !defined(__clang__)
#pragma GCC diagnostic ignored "-Wpsabi" /* the helpers below are always inlined */
#endif
typedef double v4d __attribute__((vector_size(32)));
INLINE v4d ld4(const double *p) { v4d v; memcpy(&v, p, sizeof v); return v; }
#define HSUM4(v) (((v)[0] + (v)[1]) + ((v)[2] + (v)[3]))
INLINE void gemv_rows(const double *M, const double *x, double *y, int m, int n)
{
    int k = 0, i;
    const int n4 = n & ~3;
    for (; k + 4 <= m; k += 4) {
        const double *a = M + (size_t)k * n, *b = a + n, *c = b + n, *d = c + n;
        v4d sa = {0, 0, 0, 0}, sb = sa, sc = sa, sd = sa;
        double ta = 0.0, tb = 0.0, tc = 0.0, td = 0.0;
        for (i = 0; i < n4; i += 4) {
            const v4d xv = ld4(x + i);
            sa += ld4(a + i) * xv;
            sb += ld4(b + i) * xv;
            sc += ld4(c + i) * xv;
            sd += ld4(d + i) * xv;
        }
        for (i = n4; i < n; i++) { ta += a[i] * x[i]; tb += b[i] * x[i]; tc += c[i] * x[i]; td += d[i] * x[i]; }
        y[k] = HSUM4(sa) + ta;
        y[k + 1] = HSUM4(sb) + tb;
        y[k + 2] = HSUM4(sc) + tc;
        y[k + 3] = HSUM4(sd) + td;
    }
    for (; k < m; k++) {
        const double *a = M + (size_t)k * n;
        v4d sa = {0, 0, 0, 0};
        double ta = 0.0;
        for (i = 0; i < n4; i += 4) sa += ld4(a + i) * ld4(x + i);
        for (i = n4; i < n; i++) ta += a[i] * x[i];
        y[k] = HSUM4(sa) + ta;
    }
}
#else
INLINE void gemv_rows(const double *M, const double *x, double *y, int m, int n)
{
    int k;
    for (k = 0; k < m; k++) y[k] = dot(M + (size_t)k * n, x, n);
}
#endif

/* y += sum_k v[k] Mt[k][:] (Mt row-major m x n), four rows per pass */
INLINE void gemv_t(double *y, const double *Mt, const double *v, int m, int n)
{
    int k = 0, i;
    for (; k + 4 <= m; k += 4) {
        const double *a = Mt + (size_t)k * n, *b = a + n, *c = b + n, *d = c + n;
        const double va = v[k], vb = v[k + 1], vc = v[k + 2], vd = v[k + 3];
        for (i = 0; i < n; i++) y[i] += va * a[i] + vb * b[i] + vc * c[i] + vd * d[i];
    }
    for (; k + 2 <= m; k += 2) {
        const double *a = Mt + (size_t)k * n, *b = a + n;
        const double va = v[k], vb = v[k + 1];
        for (i = 0; i < n; i++) y[i] += va * a[i] + vb * b[i];
    }
    for (; k < m; k++) axpy(y, v[k], Mt + (size_t)k * n, n);
}

/* y = B x for the 2x2-block-diagonal B stored as (b00, b01, b10, b11), each of length nb;
   block i couples entries i and i + nb */
INLINE void block_apply(const double *B, const double *x, double *y, int nb)
{
    const double *b00 = B, *b01 = B + nb, *b10 = B + 2 * nb, *b11 = B + 3 * nb;
    int i;
    for (i = 0; i < nb; i++) {
        const double p = x[i], q = x[i + nb];
        y[i] = b00[i] * p + b01[i] * q;
        y[i + nb] = b10[i] * p + b11[i] * q;
    }
}

/* ---------------------------------------------------------------------------------------- */
/* short bearing, Eqs. (5)-(7): same algebra as plant.bearing.film_force                    */
/* ---------------------------------------------------------------------------------------- */
/* returns 0 if the journal is at/over the wall or the force is not finite */
INLINE int film_force(double c, double scale, double y, double z, double vy, double vz, double om,
                      double *fy, double *fz)
{
    double yn = y / c, zn = z / c;
    double q = yn * yn + zn * zn;
    double b = (y * vy + z * vz) / (c * c);
    double a = (y * vz - z * vy) / (c * c);
    double eps, s, s_half, s2, fr, ft;
    if (!(q < 1.0)) return 0;
    eps = sqrt(q);
    s = 1.0 - q;
    s_half = sqrt(s);
    s2 = s * s;
    fr = -scale * (2.0 * (eps * om - 2.0 * a / eps) / s2 + PI_ * (1.0 + 2.0 * q) * b / (q * s2 * s_half));
    ft = scale * (PI_ * (om - 2.0 * a / q) / (2.0 * s * s_half) + 4.0 * b / (eps * s2));
    *fy = fr * yn - ft * zn;
    *fz = fr * zn + ft * yn;
    return isfinite(*fy) && isfinite(*fz);
}

/* forward-mode duals in (y, z, vy, vz) for the exact tangent */
typedef struct { double v, d[4]; } D4;

INLINE D4 dvar(double v, int i) { D4 r = {v, {0, 0, 0, 0}}; r.d[i] = 1.0; return r; }
INLINE D4 dadd(D4 a, D4 b) { int i; for (i = 0; i < 4; i++) a.d[i] += b.d[i]; a.v += b.v; return a; }
INLINE D4 dsub(D4 a, D4 b) { int i; for (i = 0; i < 4; i++) a.d[i] -= b.d[i]; a.v -= b.v; return a; }
INLINE D4 dscal(D4 a, double s) { int i; for (i = 0; i < 4; i++) a.d[i] *= s; a.v *= s; return a; }
INLINE D4 dshift(D4 a, double s) { a.v += s; return a; }
INLINE D4 dmul(D4 a, D4 b)
{
    D4 r; int i;
    r.v = a.v * b.v;
    for (i = 0; i < 4; i++) r.d[i] = a.d[i] * b.v + a.v * b.d[i];
    return r;
}
INLINE D4 ddiv(D4 a, D4 b)
{
    D4 r; int i;
    r.v = a.v / b.v;
    for (i = 0; i < 4; i++) r.d[i] = (a.d[i] - r.v * b.d[i]) / b.v;
    return r;
}
INLINE D4 dsqrt(D4 a)
{
    D4 r; int i;
    r.v = sqrt(a.v);
    for (i = 0; i < 4; i++) r.d[i] = a.d[i] / (2.0 * r.v);
    return r;
}

/* film force and its 2x4 Jacobian jac[comp][var] (var: y z vy vz) */
static int film_force_tangent(double c, double scale, double y0, double z0, double vy0, double vz0,
                              double om, double *fy, double *fz, double jac[2][4])
{
    D4 y = dvar(y0, 0), z = dvar(z0, 1), vy = dvar(vy0, 2), vz = dvar(vz0, 3);
    D4 yn = dscal(y, 1.0 / c), zn = dscal(z, 1.0 / c);
    D4 q = dadd(dmul(yn, yn), dmul(zn, zn));
    D4 b = dscal(dadd(dmul(y, vy), dmul(z, vz)), 1.0 / (c * c));
    D4 a = dscal(dsub(dmul(y, vz), dmul(z, vy)), 1.0 / (c * c));
    D4 eps, s, sh, s2, t1, t2, fr, ft, Fy, Fz;
    int i;
    if (!(q.v < 1.0)) return 0;
    eps = dsqrt(q);
    s = dshift(dscal(q, -1.0), 1.0);
    sh = dsqrt(s);
    s2 = dmul(s, s);
    t1 = ddiv(dscal(dsub(dscal(eps, om), ddiv(dscal(a, 2.0), eps)), 2.0), s2);
    t2 = ddiv(dmul(dscal(dshift(dscal(q, 2.0), 1.0), PI_), b), dmul(dmul(q, s2), sh));
    fr = dscal(dadd(t1, t2), -scale);
    t1 = ddiv(dscal(dshift(dscal(ddiv(a, q), -2.0), om), PI_), dscal(dmul(s, sh), 2.0));
    t2 = ddiv(dscal(b, 4.0), dmul(eps, s2));
    ft = dscal(dadd(t1, t2), scale);
    Fy = dsub(dmul(fr, yn), dmul(ft, zn));
    Fz = dadd(dmul(fr, zn), dmul(ft, yn));
    *fy = Fy.v;
    *fz = Fz.v;
    for (i = 0; i < 4; i++) { jac[0][i] = Fy.d[i]; jac[1][i] = Fz.d[i]; }
    if (!isfinite(*fy) || !isfinite(*fz)) return 0;
    for (i = 0; i < 4; i++) if (!isfinite(jac[0][i]) || !isfinite(jac[1][i])) return 0;
    return 1;
}

/* the NG nonlinear forces g(y); returns 0 (and the bearing in *bad) when a journal left the clearance */
INLINE int forces(const ModelData *md, const double *y, double om, const double *gam, const double *fc,
                  double *g, int *bad)
{
    int b;
    for (b = 0; b < NB; b++) {
        if (!film_force(md->clear[b], md->force_scale[b], y[2 * b], y[2 * b + 1], y[2 * NB + 2 * b],
                        y[2 * NB + 2 * b + 1], om, &g[2 * b], &g[2 * b + 1])) {
            *bad = b;
            return 0;
        }
    }
    for (b = 0; b < NA; b++) {
        const double u = y[4 * NB + b];
        g[2 * NB + b] = gam[b] * (u * u * u) + fc[b];
    }
    return 1;
}

/* g(y) and dg/dy (NG x NY, row-major) */
static int forces_tangent(const ModelData *md, const double *y, double om, const double *gam, const double *fc,
                          double *g, double *dg, int *bad)
{
    int b, i;
    double jac[2][4];
    memset(dg, 0, sizeof(double) * NG * NY);
    for (b = 0; b < NB; b++) {
        if (!film_force_tangent(md->clear[b], md->force_scale[b], y[2 * b], y[2 * b + 1], y[2 * NB + 2 * b],
                                y[2 * NB + 2 * b + 1], om, &g[2 * b], &g[2 * b + 1], jac)) {
            *bad = b;
            return 0;
        }
        for (i = 0; i < 2; i++) {
            dg[(2 * b + i) * NY + 2 * b] = jac[i][0];
            dg[(2 * b + i) * NY + 2 * b + 1] = jac[i][1];
            dg[(2 * b + i) * NY + 2 * NB + 2 * b] = jac[i][2];
            dg[(2 * b + i) * NY + 2 * NB + 2 * b + 1] = jac[i][3];
        }
    }
    for (b = 0; b < NA; b++) {
        const double u = y[4 * NB + b];
        g[2 * NB + b] = gam[b] * (u * u * u) + fc[b];
        dg[(2 * NB + b) * NY + 4 * NB + b] = 3.0 * gam[b] * u * u;
    }
    return 1;
}

INLINE double ecc(const ModelData *md, const double *y, int b)
{
    return sqrt(y[2 * b] * y[2 * b] + y[2 * b + 1] * y[2 * b + 1]) / md->clear[b];
}

/* ---------------------------------------------------------------------------------------- */
/* Rosenbrock-W coefficients: ROS34PW2 (alpha, Gamma, b, b_hat) -> transformed a, c, m       */
/* ---------------------------------------------------------------------------------------- */
static void ros_coefficients(Instance *in)
{
    const double g = 4.3586652150845900e-01;
    const double al[NSTAGE][NSTAGE] = {
        {0, 0, 0, 0},
        {8.7173304301691801e-01, 0, 0, 0},
        {8.4457060015369423e-01, -1.1299064236484185e-01, 0, 0},
        {0, 0, 1.0, 0}};
    const double ga[NSTAGE][NSTAGE] = {
        {g, 0, 0, 0},
        {-8.7173304301691801e-01, g, 0, 0},
        {-9.0338057013044082e-01, 5.4180672388095326e-02, g, 0},
        {2.4212380706095346e-01, -1.2232505839045147e+00, 5.4526025533510214e-01, g}};
    const double bb[NSTAGE] = {2.4212380706095346e-01, -1.2232505839045147e+00, 1.5452602553351020e+00,
                               4.3586652150845900e-01};
    const double bh[NSTAGE] = {3.7810903145819369e-01, -9.6042292212423178e-02, 5.0000000000000000e-01,
                               2.1793326075422950e-01};
    double gi[NSTAGE][NSTAGE] = {{0}};
    int i, j, k;
    /* inverse of the lower-triangular Gamma */
    for (i = 0; i < NSTAGE; i++) {
        gi[i][i] = 1.0 / ga[i][i];
        for (j = 0; j < i; j++) {
            double s = 0.0;
            for (k = j; k < i; k++) s += ga[i][k] * gi[k][j];
            gi[i][j] = -s / ga[i][i];
        }
    }
    for (i = 0; i < NSTAGE; i++) {
        for (j = 0; j < NSTAGE; j++) {
            double s = 0.0;
            for (k = 0; k < NSTAGE; k++) s += al[i][k] * gi[k][j];
            in->ra[i][j] = s;
            in->rc[i][j] = (i == j ? 1.0 / ga[i][i] : 0.0) - gi[i][j];
        }
        in->rm[i] = 0.0;
        in->rme[i] = 0.0;
    }
    for (j = 0; j < NSTAGE; j++)
        for (k = 0; k < NSTAGE; k++) {
            in->rm[j] += bb[k] * gi[k][j];
            in->rme[j] += (bb[k] - bh[k]) * gi[k][j];
        }
    in->rgam = g;
}

/* ---------------------------------------------------------------------------------------- */
/* per-(basis, step) data: D^-1 = (I/(h g) - Lambda)^-1 by 2x2 blocks, P = D^-1 U, E = C P   */
/* ---------------------------------------------------------------------------------------- */
static const Level *get_level(Instance *in, const Basis *B, int j, double hb)
{
    Level *L = &in->lev[j];
    const int ns = in->md.ns, nb = ns / 2, nr = in->md.n_rot;
    const double *l00 = B->blocks, *l01 = B->blocks + nb, *l10 = B->blocks + 2 * nb, *l11 = B->blocks + 3 * nb;
    int i, k;
    double sigma;
    if (L->valid) return L;
    L->h = ldexp(hb, -j);
    sigma = 1.0 / (L->h * in->rgam);
    for (i = 0; i < nb; i++) {
        double a = sigma - l00[i], b = -l01[i], c = -l10[i], d = sigma - l11[i];
        double det = a * d - b * c;
        double d00 = d / det, d01 = -b / det, d10 = -c / det, d11 = a / det;
        L->D[i] = d00; L->D[nb + i] = d01; L->D[2 * nb + i] = d10; L->D[3 * nb + i] = d11;
        L->DL[i] = d00 * l00[i] + d01 * l10[i];
        L->DL[nb + i] = d00 * l01[i] + d01 * l11[i];
        L->DL[2 * nb + i] = d10 * l00[i] + d11 * l10[i];
        L->DL[3 * nb + i] = d10 * l01[i] + d11 * l11[i];
    }
    block_apply(L->D, B->e, L->De, nb);
    for (k = 0; k < NG; k++) block_apply(L->D, B->Ut + (size_t)k * ns, L->Pt + (size_t)k * ns, nb);
    for (k = 0; k < nr; k++) block_apply(L->D, B->Ugt + (size_t)k * ns, L->Pg + (size_t)k * ns, nb);
    for (k = 0; k < NY; k++)
        for (i = 0; i < NG; i++) L->E[k * NG + i] = dot(B->C + (size_t)k * ns, L->Pt + (size_t)i * ns, ns);
    L->valid = 1;
    return L;
}

static void invalidate_levels(Instance *in)
{
    int j;
    for (j = 0; j <= JMAX; j++) in->lev[j].valid = 0;
    in->m6_valid = 0;
}

/* ---------------------------------------------------------------------------------------- */
/* one ROS34PW2 step of size L->h from in->s.z into in->znew (y_new = y there)                */
/* returns 1 on success, 0 if a stage left the clearance (bearing in *bad, -1: not finite)   */
/* ---------------------------------------------------------------------------------------- */
HOT static int ros_step(Instance *in, const Basis *B, const Level *L, double *y_new, double *err, int *bad)
{
    const ModelData *md = &in->md;
    const int ns = md->ns, nr = md->n_rot, nb = ns / 2;
    const double h = L->h, om = in->s.omega, *gam = in->s.gamma, dom = om - B->speed;
    const double *z = in->s.z;
    double y0[NY], ys[NY], g[NG], gq[NG], dJ[NG * NY], Kc[NG * NG], Ki[NG * NG], M6[NG * NY], t[NY], q[NG], e[NY];
    int i, j, k, st, fresh;

    gemv_rows(B->C, z, y0, NY, ns);
    for (k = 0; k < NY; k++) y0[k] += B->y_eq[k];
    /* W's bearing tangent: taken at y0 every s.reuse base steps (and at every halved step), else kept
       (a W-method keeps its order with any W). Everything here is a function of the FMU state. */
    fresh = in->s.jage <= 0 || in->s.jage >= in->s.reuse || in->s.level > 0;
    if (fresh) {
        memcpy(in->s.yj, y0, sizeof y0);
        in->s.jage = 0;
        in->m6_valid = 0;
    }
    if (!(in->m6_valid && in->m6_L == L && in->m6_om == om && memcmp(in->m6_gam, gam, sizeof in->m6_gam) == 0)) {
        if (!forces_tangent(md, in->s.yj, om, gam, in->s.fc, g, dJ, bad)) return 0;
        for (k = 0; k < NG * NY; k++) dJ[k] -= B->J[k];
        /* Woodbury capacitance Kc = I - dJ E, and M6 = Kc^-1 dJ (so q = M6 t below) */
        for (i = 0; i < NG; i++)
            for (j = 0; j < NG; j++) {
                double s1 = (i == j) ? 1.0 : 0.0;
                for (k = 0; k < NY; k++) s1 -= dJ[i * NY + k] * L->E[k * NG + j];
                Kc[i * NG + j] = s1;
            }
        if (!invert_small(Kc, NG, Ki)) { *bad = -1; return 0; }
        for (i = 0; i < NG; i++)
            for (k = 0; k < NY; k++) {
                double s1 = 0.0;
                for (j = 0; j < NG; j++) s1 += Ki[i * NG + j] * dJ[j * NY + k];
                M6[i * NY + k] = s1;
            }
        memcpy(in->m6, M6, sizeof M6);
        in->m6_L = L;
        in->m6_om = om;
        memcpy(in->m6_gam, gam, sizeof in->m6_gam);
        in->m6_valid = 1;
    } else {
        memcpy(M6, in->m6, sizeof M6);
    }
    if (!fresh && !forces(md, y0, om, gam, in->s.fc, g, bad)) return 0;
    in->s.jage++;
    if (dom != 0.0) gemv_rows(B->Rv, z, in->rz, nr, ns);

    for (st = 0; st < NSTAGE; st++) {
        const double *zs = z;
        double *s0 = in->sv, *u = in->u[st];
        /* stage state z + sum_j a_ij u_j and its bearing coordinates */
        memcpy(ys, y0, sizeof ys);
        if (st > 0) {
            memcpy(in->zs, z, sizeof(double) * ns);
            for (j = 0; j < st; j++) {
                const double a = in->ra[st][j];
                if (a == 0.0) continue;
                axpy(in->zs, a, in->u[j], ns);
                for (k = 0; k < NY; k++) ys[k] += a * in->cu[j][k];
            }
            zs = in->zs;
            if (!forces(md, ys, om, gam, in->s.fc, g, bad)) return 0;
        }
        /* g - J_k (y - y_k): the part of the forces that Lambda does not hold */
        for (i = 0; i < NG; i++) {
            double s1 = g[i];
            for (k = 0; k < NY; k++) s1 -= B->J[i * NY + k] * (ys[k] - B->y_eq[k]);
            gq[i] = s1;
        }
        /* s0 = D (Lambda zs + e + sum_j c_ij/h u_j + dom Ug Rv zs) */
        block_apply(L->DL, zs, s0, nb);
        for (i = 0; i < ns; i++) s0[i] += L->De[i];
        for (j = 0; j < st; j++) axpy(s0, in->rc[st][j] / h, in->du[j], ns);
        if (dom != 0.0) {
            for (k = 0; k < nr; k++) {
                double rk = in->rz[k];
                for (j = 0; j < st; j++) rk += in->ra[st][j] * in->ru[j][k];
                in->rzs[k] = dom * rk;
            }
            gemv_t(s0, L->Pg, in->rzs, nr, ns);
        }
        /* u = s0 + P (gq + Kc^-1 dJ C (s0 + P gq)) */
        gemv_rows(B->C, s0, t, NY, ns);
        for (k = 0; k < NY; k++) {
            double s1 = t[k];
            for (i = 0; i < NG; i++) s1 += L->E[k * NG + i] * gq[i];
            t[k] = s1;
        }
        for (i = 0; i < NG; i++) {
            double s1 = 0.0;
            for (k = 0; k < NY; k++) s1 += M6[i * NY + k] * t[k];
            q[i] = s1;
        }
        for (i = 0; i < NG; i++) gq[i] += q[i];
        memcpy(u, s0, sizeof(double) * ns);
        gemv_t(u, L->Pt, gq, NG, ns);
        for (k = 0; k < NY; k++) {
            double s1 = t[k];
            for (i = 0; i < NG; i++) s1 += L->E[k * NG + i] * q[i];
            in->cu[st][k] = s1;
        }
        if (st < NSTAGE - 1) {
            block_apply(L->D, u, in->du[st], nb);
            if (dom != 0.0) gemv_rows(B->Rv, u, in->ru[st], nr, ns);
        }
    }
    memcpy(in->znew, z, sizeof(double) * ns);
    memcpy(y_new, y0, sizeof y0);
    memset(e, 0, sizeof e);
    for (st = 0; st < NSTAGE; st++) {
        axpy(in->znew, in->rm[st], in->u[st], ns);
        for (k = 0; k < NY; k++) {
            y_new[k] += in->rm[st] * in->cu[st][k];
            e[k] += in->rme[st] * in->cu[st][k];
        }
    }
    /* local error of the relative journal and the foundation y displacements, per c_r */
    *err = 0.0;
    for (k = 0; k < 2 * NB; k++) if (fabs(e[k]) > *err) *err = fabs(e[k]);
    for (k = 4 * NB; k < NY; k++) if (fabs(e[k]) > *err) *err = fabs(e[k]);
    *err /= md->clearance;
    if (!isfinite(*err)) { *bad = -1; return 0; }
    for (k = 0; k < NY; k++)
        if (!isfinite(y_new[k])) { *bad = -1; return 0; }
    for (k = 0; k < ns; k++)
        if (!isfinite(in->znew[k])) { *bad = -1; return 0; }
    return 1;
}

/* ---------------------------------------------------------------------------------------- */
/* states and outputs                                                                       */
/* ---------------------------------------------------------------------------------------- */
/* w = w_k + V_k z */
static void full_state(const Instance *in, const Basis *B, const double *z, double *w)
{
    int i, ns = in->md.ns;
    gemv_rows(B->V, z, w, ns, ns);
    for (i = 0; i < ns; i++) w[i] += B->w_eq[i];
}

/* z = V_k^-1 (w - w_k) */
static void modal_state(const Instance *in, const Basis *B, const double *w, double *z)
{
    int i, ns = in->md.ns;
    for (i = 0; i < ns; i++) in->wn[i] = w[i] - B->w_eq[i];
    gemv_rows(B->Vinv, in->wn, z, ns, ns);
}

static int nearest_basis(const ModelData *md, double om)
{
    int b, best = 0;
    for (b = 1; b < md->n_basis; b++)
        if (fabs(om - md->basis[b].speed) < fabs(om - md->basis[best].speed)) best = b;
    return best;
}

HOT static void update_outputs(Instance *in)
{
    const ModelData *md = &in->md;
    const Basis *B = &md->basis[in->s.k];
    int k, b, bad;
    double g[NG];
    if (in->out_valid) return;
    gemv_rows(B->O, in->s.z, in->out, NOUT, md->ns);
    gemv_rows(B->C, in->s.z, in->yout, NY, md->ns);
    for (k = 0; k < NOUT; k++) in->out[k] += B->o_eq[k];
    for (k = 0; k < NY; k++) in->yout[k] += B->y_eq[k];
    for (b = 0; b < NB; b++) in->eps[b] = ecc(md, in->yout, b);
    if (forces(md, in->yout, in->s.omega, in->s.gamma, in->s.fc, g, &bad)) {
        for (k = 0; k < 2 * NB; k++) in->fb[k] = g[k];
        for (b = 0; b < NA; b++) in->fctl[b] = g[2 * NB + b];
    } else { /* only reachable at contact: report no film force rather than NaN */
        for (k = 0; k < 2 * NB; k++) in->fb[k] = 0.0;
        for (b = 0; b < NA; b++) {
            const double u = in->yout[4 * NB + b];
            in->fctl[b] = in->s.gamma[b] * u * u * u + in->s.fc[b];
        }
    }
    in->out_valid = 1;
}

/* static equilibrium K x = P g(Q x, 0) + f_g (Eq. 2) by damped Newton, as plant.equilibrium */
static int solve_equilibrium(Instance *in, double om, double *x)
{
    const ModelData *md = &in->md;
    const int n = md->n_dof;
    double *res = in->wfull, *trial = in->wfull + n, *rt = in->wfull + 2 * n, *dx = in->wn, *A = in->wnn;
    double y[NY], g[NG], dg[NG * NY], scale = 0.0, norm0, normt = 0.0, step;
    int it, i, j, b, c, bad;
    /* (dof, sign) lists of the force map P (column gi) and of the displacement part of Q (row k) */
    int pd[NG][2], qd[NY][2];
    double ps[NG][2], qs[NY][2];
    int ycols[2 * NB + NA_]; /* the displacement coordinates of y */
    for (b = 0; b < NY; b++) { qd[b][0] = qd[b][1] = -1; qs[b][0] = qs[b][1] = 0.0; }
    for (b = 0; b < NB; b++)
        for (c = 0; c < 2; c++) {
            pd[2 * b + c][0] = md->jdof[b][c]; ps[2 * b + c][0] = 1.0;
            pd[2 * b + c][1] = md->fdof[b][c]; ps[2 * b + c][1] = -1.0;
            qd[2 * b + c][0] = md->jdof[b][c]; qs[2 * b + c][0] = 1.0;
            qd[2 * b + c][1] = md->fdof[b][c]; qs[2 * b + c][1] = -1.0;
            ycols[2 * b + c] = 2 * b + c;
        }
    for (b = 0; b < NA; b++) {
        pd[2 * NB + b][0] = md->adof[b]; ps[2 * NB + b][0] = 1.0; pd[2 * NB + b][1] = -1; ps[2 * NB + b][1] = 0.0;
        qd[4 * NB + b][0] = md->adof[b]; qs[4 * NB + b][0] = 1.0; qd[4 * NB + b][1] = -1; qs[4 * NB + b][1] = 0.0;
        ycols[2 * NB + b] = 4 * NB + b;
    }
    for (i = 0; i < n; i++) scale += fabs(md->fg[i]);
#define YOFX(xx)                                                                                   \
    do {                                                                                           \
        memset(y, 0, sizeof y);                                                                    \
        for (b = 0; b < NB; b++)                                                                   \
            for (c = 0; c < 2; c++)                                                                \
                y[2 * b + c] = (xx)[md->jdof[b][c]] - (md->fdof[b][c] < 0 ? 0.0 : (xx)[md->fdof[b][c]]); \
        for (b = 0; b < NA; b++) y[4 * NB + b] = (xx)[md->adof[b]];                                \
    } while (0)
#define RESIDUAL(xx, rr, ok)                                                                       \
    do {                                                                                           \
        YOFX(xx);                                                                                  \
        ok = forces(md, y, om, in->s.gamma, in->s.fc, g, &bad);                                    \
        if (ok) {                                                                                  \
            for (i = 0; i < n; i++) rr[i] = dot(md->K + (size_t)i * n, xx, n) - md->fg[i];        \
            for (i = 0; i < NG; i++)                                                               \
                for (j = 0; j < 2; j++)                                                            \
                    if (pd[i][j] >= 0) rr[pd[i][j]] -= ps[i][j] * g[i];                            \
        }                                                                                          \
    } while (0)
    {
        int ok;
        RESIDUAL(x, res, ok);
        if (!ok) return 0;
    }
    for (it = 1; it <= 60; it++) {
        int ok;
        double dxn = 0.0, xn = 0.0;
        YOFX(x);
        if (!forces_tangent(md, y, om, in->s.gamma, in->s.fc, g, dg, &bad)) return 0;
        memcpy(A, md->K, sizeof(double) * n * n);
        for (i = 0; i < NG; i++)
            for (j = 0; j < 2 * NB + NA; j++) {
                int k = ycols[j], a, e;
                double d = dg[i * NY + k];
                if (d == 0.0) continue;
                for (a = 0; a < 2; a++) {
                    if (pd[i][a] < 0) continue;
                    for (e = 0; e < 2; e++) {
                        if (qd[k][e] < 0) continue;
                        A[pd[i][a] * n + qd[k][e]] -= ps[i][a] * d * qs[k][e];
                    }
                }
            }
        if (!lu_factor(A, n, in->piv)) return 0;
        for (i = 0; i < n; i++) dx[i] = -res[i];
        lu_solve(A, n, in->piv, dx);
        norm0 = sqrt(dot(res, res, n));
        step = 1.0;
        while (step > 1e-6) {
            for (i = 0; i < n; i++) trial[i] = x[i] + step * dx[i];
            RESIDUAL(trial, rt, ok);
            if (!ok) { step *= 0.5; continue; }
            normt = sqrt(dot(rt, rt, n));
            if (normt < (1.0 - 1e-4 * step) * norm0 || step < 1e-3) break;
            step *= 0.5;
        }
        if (!(step > 1e-6)) return 0;
        memcpy(x, trial, sizeof(double) * n);
        memcpy(res, rt, sizeof(double) * n);
        for (i = 0; i < n; i++) { dxn += (step * dx[i]) * (step * dx[i]); xn += x[i] * x[i]; }
        if (normt <= 1e-11 * scale && sqrt(dxn) <= 1e-9 * md->clearance + 1e-12 * sqrt(xn)) return it;
    }
#undef RESIDUAL
#undef YOFX
    return 0;
}

static fmi2Status initialize_state(Instance *in)
{
    const ModelData *md = &in->md;
    const int n = md->n_dof, ns = md->ns;
    double *w = in->wfull + 3 * n; /* ns doubles after the Newton scratch */
    double y[NY];
    int k, i, b;
    const Basis *B;
    if (in->s.init_mode != 2 && !(in->s.omega > 0.0))
        return FAIL(in, "init_mode %d needs Omega > 0 (got %g rad/s): the static equilibrium has no "
                    "load capacity at zero speed", in->s.init_mode, in->s.omega);
    k = nearest_basis(md, in->s.omega);
    B = &md->basis[k];
    if (in->s.init_mode == 2) {
        memcpy(w, in->s.x0, sizeof(double) * n);
        memcpy(w + n, in->s.v0, sizeof(double) * n);
    } else {
        int it;
        for (i = 0; i < n; i++) w[i] = B->w_eq[i];
        it = solve_equilibrium(in, in->s.omega, w);
        if (!it)
            return FAIL(in, "no static equilibrium found at Omega = %g rad/s, gamma = %g N/m^3 "
                        "(Newton from the equilibrium at %g rad/s failed)", in->s.omega, in->s.gamma[0], B->speed);
        logmsg(in, fmi2OK, LOG_EVENTS, "equilibrium at %.9g rad/s in %d Newton iterations", in->s.omega, it);
        for (i = 0; i < n; i++) w[n + i] = 0.0;
        if (in->s.init_mode == 1) {
            double cs = cos(in->s.phase), sn = sin(in->s.phase);
            for (i = 0; i < ns; i++) w[i] += 2.0 * in->s.amp * (B->mode_re[i] * cs - B->mode_im[i] * sn);
        }
    }
    for (b = 0; b < NB; b++)
        for (i = 0; i < 2; i++) y[2 * b + i] = w[md->jdof[b][i]] - (md->fdof[b][i] < 0 ? 0.0 : w[md->fdof[b][i]]);
    for (b = 0; b < NB; b++) {
        double e = ecc(md, y, b);
        if (!(e < in->s.climit))
            return FAIL(in, "the initial state puts journal %d at eccentricity ratio %.6g >= contact_limit %.6g",
                        b + 1, e, in->s.climit);
    }
    for (i = 0; i < ns; i++)
        if (!isfinite(w[i])) return FAIL(in, "the initial state is not finite (entry %d)", i);
    in->s.k = k;
    modal_state(in, B, w, in->s.z);
    in->s.time = in->s.t_start;
    in->s.level = 0;
    in->s.contact = 0;
    in->s.substeps = 0;
    in->s.initialized = 1;
    in->s.jage = 0;
    in->s.init_dirty = 0;
    in->out_valid = 0;
    invalidate_levels(in);
    return fmi2OK;
}

static void set_defaults(Instance *in)
{
    const ModelData *md = &in->md;
    int i;
    in->s.time = in->s.t_start = 0.0;
    in->s.omega = md->omega_nominal;
    for (i = 0; i < NA_; i++) {
        in->s.fc[i] = 0.0;
        in->s.gamma[i] = i < NA ? md->gamma0[i] : 0.0;
    }
    in->s.amp = 0.0;
    in->s.phase = 0.0;
    in->s.max_step = 1e-4;
    in->s.tol = 1e-5;
    in->s.climit = 0.98;
    in->s.init_mode = 0;
    in->s.adaptive = 1;
    in->s.reuse = TANGENT_REUSE_DEFAULT;
    in->s.jage = 0;
    in->s.k = nearest_basis(md, in->s.omega);
    in->s.level = 0;
    in->s.contact = 0;
    in->s.substeps = 0;
    in->s.phase_state = PH_INSTANTIATED;
    in->s.initialized = 0;
    in->s.init_dirty = 1;
    for (i = 0; i < md->n_dof; i++) {
        in->s.x0[i] = md->basis[in->s.k].w_eq[i];
        in->s.v0[i] = 0.0;
    }
    memset(in->s.z, 0, sizeof(double) * md->ns);
    in->out_valid = 0;
    invalidate_levels(in);
}

/* ---------------------------------------------------------------------------------------- */
/* FMI 2.0 common functions                                                                 */
/* ---------------------------------------------------------------------------------------- */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

static void free_instance(Instance *in)
{
    int j;
    if (!in) return;
    free(in->md.buf);
    free(in->md.basis);
    free(in->s.z); free(in->s.x0); free(in->s.v0);
    for (j = 0; j <= JMAX; j++) {
        free(in->lev[j].D); free(in->lev[j].DL); free(in->lev[j].De);
        free(in->lev[j].Pt); free(in->lev[j].Pg); free(in->lev[j].E);
    }
    for (j = 0; j < NSTAGE; j++) { free(in->u[j]); free(in->du[j]); free(in->ru[j]); }
    free(in->zs); free(in->sv); free(in->rz); free(in->rzs); free(in->znew);
    free(in->wfull); free(in->wn); free(in->wnn); free(in->piv);
    free(in->name);
    free(in);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Instance *in;
    int j, ns, n, nr, ok = 1;
    (void)visible;
    if (!functions || !functions->logger) return NULL;
    in = (Instance *)calloc(1, sizeof(Instance));
    if (!in) return NULL;
    in->logger = functions->logger;
    in->env = functions->componentEnvironment;
    in->name = (char *)malloc(strlen(instanceName ? instanceName : "rotor") + 1);
    if (!in->name) { free(in); return NULL; }
    strcpy(in->name, instanceName ? instanceName : "rotor");
    in->logging_on = loggingOn ? 1 : 0;
    in->categories = LOG_EVENTS | LOG_WARNING | LOG_ERROR;
    if (fmuType != fmi2CoSimulation) {
        logmsg(in, fmi2Error, LOG_ERROR, "this FMU supports Co-Simulation only");
        free_instance(in);
        return NULL;
    }
    if (!load_data(in, fmuResourceLocation, fmuGUID)) {
        free_instance(in);
        return NULL;
    }
    n = in->md.n_dof;
    ns = in->md.ns;
    nr = in->md.n_rot > 0 ? in->md.n_rot : 1;
    in->s.z = (double *)calloc((size_t)ns, sizeof(double));
    in->s.x0 = (double *)calloc((size_t)n, sizeof(double));
    in->s.v0 = (double *)calloc((size_t)n, sizeof(double));
    for (j = 0; j <= JMAX; j++) {
        Level *L = &in->lev[j];
        L->D = (double *)calloc(2 * (size_t)ns, sizeof(double));
        L->DL = (double *)calloc(2 * (size_t)ns, sizeof(double));
        L->De = (double *)calloc((size_t)ns, sizeof(double));
        L->Pt = (double *)calloc((size_t)NG * ns, sizeof(double));
        L->Pg = (double *)calloc((size_t)nr * ns, sizeof(double));
        L->E = (double *)calloc(NY * NG, sizeof(double));
        ok = ok && L->D && L->DL && L->De && L->Pt && L->Pg && L->E;
    }
    for (j = 0; j < NSTAGE; j++) {
        in->u[j] = (double *)calloc((size_t)ns, sizeof(double));
        in->du[j] = (double *)calloc((size_t)ns, sizeof(double));
        in->ru[j] = (double *)calloc((size_t)nr, sizeof(double));
        ok = ok && in->u[j] && in->du[j] && in->ru[j];
    }
    in->zs = (double *)calloc((size_t)ns, sizeof(double));
    in->sv = (double *)calloc((size_t)ns, sizeof(double));
    in->znew = (double *)calloc((size_t)ns, sizeof(double));
    in->rz = (double *)calloc((size_t)nr, sizeof(double));
    in->rzs = (double *)calloc((size_t)nr, sizeof(double));
    in->wfull = (double *)calloc(3 * (size_t)n + ns, sizeof(double));
    in->wn = (double *)calloc((size_t)ns, sizeof(double));
    in->wnn = (double *)calloc((size_t)n * n, sizeof(double));
    in->piv = (int *)calloc((size_t)n, sizeof(int));
    ok = ok && in->s.z && in->s.x0 && in->s.v0 && in->zs && in->sv && in->znew && in->rz
         && in->rzs && in->wfull && in->wn && in->wnn && in->piv;
    if (!ok) {
        logmsg(in, fmi2Error, LOG_ERROR, "out of memory");
        free_instance(in);
        return NULL;
    }
    ros_coefficients(in);
    set_defaults(in);
    logmsg(in, fmi2OK, LOG_EVENTS, "instantiated: %d DOFs, %d basis speed(s), nominal %.9g rad/s",
           n, in->md.n_basis, in->md.omega_nominal);
    return in;
}

void fmi2FreeInstance(fmi2Component c) { free_instance((Instance *)c); }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    Instance *in = (Instance *)c;
    size_t i;
    if (!in) return fmi2Error;
    in->logging_on = loggingOn ? 1 : 0;
    if (nCategories == 0) {
        in->categories = LOG_EVENTS | LOG_WARNING | LOG_ERROR | LOG_ALL;
        return fmi2OK;
    }
    in->categories = 0;
    for (i = 0; i < nCategories; i++) {
        const char *cat = categories[i];
        if (!cat) continue;
        if (!strcmp(cat, "logEvents")) in->categories |= LOG_EVENTS;
        else if (!strcmp(cat, "logStatusWarning")) in->categories |= LOG_WARNING;
        else if (!strcmp(cat, "logStatusError")) in->categories |= LOG_ERROR;
        else if (!strcmp(cat, "logAll")) in->categories |= LOG_ALL;
        else return FAIL(in, "fmi2SetDebugLogging: unknown log category '%s'", cat);
    }
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Instance *in = (Instance *)c;
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    if (!in) return fmi2Error;
    if (in->s.phase_state != PH_INSTANTIATED)
        return FAIL(in, "fmi2SetupExperiment is only allowed after fmi2Instantiate or fmi2Reset");
    if (!isfinite(startTime)) return FAIL(in, "fmi2SetupExperiment: start time %g is not finite", startTime);
    in->s.t_start = in->s.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    Instance *in = (Instance *)c;
    if (!in) return fmi2Error;
    if (in->s.phase_state != PH_INSTANTIATED)
        return FAIL(in, "fmi2EnterInitializationMode is only allowed after fmi2Instantiate or fmi2Reset");
    in->s.phase_state = PH_INIT;
    in->s.init_dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Instance *in = (Instance *)c;
    fmi2Status st;
    if (!in) return fmi2Error;
    if (in->s.phase_state != PH_INIT) return FAIL(in, "fmi2ExitInitializationMode outside initialization mode");
    st = in->s.init_dirty ? initialize_state(in) : fmi2OK;
    if (st != fmi2OK) { in->s.phase_state = PH_ERROR; return st; }
    in->s.phase_state = PH_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    Instance *in = (Instance *)c;
    if (!in) return fmi2Error;
    in->s.phase_state = PH_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    Instance *in = (Instance *)c;
    if (!in) return fmi2Error;
    set_defaults(in);
    return fmi2OK;
}

/* ---------------------------------------------------------------------------------------- */
/* get / set                                                                                */
/* ---------------------------------------------------------------------------------------- */
static int ensure_outputs(Instance *in)
{
    if (in->s.phase_state == PH_INIT && in->s.init_dirty) {
        if (initialize_state(in) != fmi2OK) return 0;
    }
    if (!in->s.initialized) return 0;
    update_outputs(in);
    return 1;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    Instance *in = (Instance *)c;
    const ModelData *md;
    size_t i;
    int have_w = 0;
    double *w;
    if (!in) return fmi2Error;
    md = &in->md;
    w = in->wfull + 3 * md->n_dof;
    for (i = 0; i < nvr; i++) {
        fmi2ValueReference r = vr[i];
        if (r >= VR_X && r < VR_V + (fmi2ValueReference)md->n_dof
            && (r < VR_X + (fmi2ValueReference)md->n_dof || r >= VR_V)) {
            if (!have_w) {
                if (!ensure_outputs(in)) return FAIL(in, "fmi2GetReal: the state is not available before initialization");
                full_state(in, &md->basis[in->s.k], in->s.z, w);
                have_w = 1;
            }
            value[i] = r >= VR_V ? w[md->n_dof + (r - VR_V)] : w[r - VR_X];
        }
        else if (r == VR_OMEGA) value[i] = in->s.omega;
        else if (r >= VR_FC0 && r < VR_FC0 + NA) value[i] = in->s.fc[r - VR_FC0];
        else if (r >= VR_OUT0 && r < VR_OUT0 + NOUT + 3 * NB + NA) {
            if (!ensure_outputs(in)) return FAIL(in, "fmi2GetReal: outputs are not available before initialization");
            if (r < VR_OUT0 + NOUT) value[i] = in->out[r - VR_OUT0];
            else if (r >= VR_EPS0 && r < VR_EPS0 + NB) value[i] = in->eps[r - VR_EPS0];
            else if (r >= VR_FB0 && r < VR_FB0 + 2 * NB) value[i] = in->fb[r - VR_FB0];
            else value[i] = in->fctl[r - VR_FCTL0];
        }
        else if (r == VR_GAMMA) value[i] = in->s.gamma[0];
        else if (r >= VR_GAMMA_EACH0 && r < VR_GAMMA_EACH0 + NA) value[i] = in->s.gamma[r - VR_GAMMA_EACH0];
        else if (r == VR_AMP) value[i] = in->s.amp;
        else if (r == VR_PHASE) value[i] = in->s.phase;
        else if (r == VR_MAXSTEP) value[i] = in->s.max_step;
        else if (r == VR_TOL) value[i] = in->s.tol;
        else if (r == VR_CLIMIT) value[i] = in->s.climit;
        else if (r == VR_OMEGA_W) value[i] = md->omega_w;
        else if (r == VR_OMEGA_NOM) value[i] = md->omega_nominal;
        else if (r == VR_CLEARANCE) value[i] = md->clearance;
        else if (r >= VR_X0 && r < VR_X0 + (fmi2ValueReference)md->n_dof) value[i] = in->s.x0[r - VR_X0];
        else if (r >= VR_V0 && r < VR_V0 + (fmi2ValueReference)md->n_dof) value[i] = in->s.v0[r - VR_V0];
        else return FAIL(in, "fmi2GetReal: unknown value reference %u", (unsigned)r);
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    Instance *in = (Instance *)c;
    size_t i;
    if (!in) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        if (vr[i] == VRI_INIT_MODE) value[i] = in->s.init_mode;
        else if (vr[i] == VRI_SUBSTEPS) value[i] = in->s.substeps;
        else if (vr[i] == VRI_BASIS) value[i] = in->s.k;
        else if (vr[i] == VRI_TANGENT_REUSE) value[i] = in->s.reuse;
        else return FAIL(in, "fmi2GetInteger: unknown value reference %u", (unsigned)vr[i]);
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    Instance *in = (Instance *)c;
    size_t i;
    if (!in) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        if (vr[i] == VRB_CONTACT) {
            if (in->s.phase_state == PH_INIT && !ensure_outputs(in))
                return FAIL(in, "fmi2GetBoolean: contact is not available before initialization");
            value[i] = in->s.contact ? fmi2True : fmi2False;
        } else if (vr[i] == VRB_ADAPTIVE) value[i] = in->s.adaptive ? fmi2True : fmi2False;
        else return FAIL(in, "fmi2GetBoolean: unknown value reference %u", (unsigned)vr[i]);
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    (void)vr; (void)value;
    if (!c) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    return FAIL((Instance *)c, "fmi2GetString: this FMU has no String variables");
}

static int settable_parameter(Instance *in, const char *what)
{
    if (in->s.phase_state == PH_INSTANTIATED || in->s.phase_state == PH_INIT) return 1;
    logmsg(in, fmi2Error, LOG_ERROR, "%s can only be set before fmi2ExitInitializationMode", what);
    return 0;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    Instance *in = (Instance *)c;
    const ModelData *md;
    size_t i;
    if (!in) return fmi2Error;
    md = &in->md;
    if (in->s.phase_state == PH_ERROR || in->s.phase_state == PH_TERMINATED)
        return FAIL(in, "fmi2SetReal after an error or fmi2Terminate (call fmi2Reset)");
    for (i = 0; i < nvr; i++) {
        fmi2ValueReference r = vr[i];
        double v = value[i];
        if (!isfinite(v)) return FAIL(in, "fmi2SetReal: value %g for reference %u is not finite", v, (unsigned)r);
        if (r == VR_OMEGA) {
            if (v < 0.0) return FAIL(in, "Omega = %g rad/s must be >= 0", v);
            if (v != in->s.omega) in->out_valid = 0;
            in->s.omega = v;
        } else if (r >= VR_FC0 && r < VR_FC0 + NA) {
            in->s.fc[r - VR_FC0] = v;
            in->out_valid = 0;
        } else if (r == VR_GAMMA) {
            int a;
            for (a = 0; a < NA; a++) in->s.gamma[a] = v;
            in->out_valid = 0;
        } else if (r >= VR_GAMMA_EACH0 && r < VR_GAMMA_EACH0 + NA) {
            in->s.gamma[r - VR_GAMMA_EACH0] = v;
            in->out_valid = 0;
        } else if (r == VR_TOL) {
            if (!(v > 0.0 && v < 1.0)) return FAIL(in, "tolerance = %g must be in (0, 1)", v);
            in->s.tol = v;
        } else if (r == VR_AMP || r == VR_PHASE || r == VR_MAXSTEP || r == VR_CLIMIT
                   || (r >= VR_X0 && r < VR_X0 + (fmi2ValueReference)md->n_dof)
                   || (r >= VR_V0 && r < VR_V0 + (fmi2ValueReference)md->n_dof)) {
            if (!settable_parameter(in, "this parameter")) return fmi2Error;
            if (r == VR_AMP) {
                if (!(v >= 0.0 && v < 1.0)) return FAIL(in, "init_amplitude = %g must be in [0, 1) (per c_r)", v);
                in->s.amp = v;
            } else if (r == VR_PHASE) in->s.phase = v;
            else if (r == VR_MAXSTEP) {
                if (!(v >= 1e-9 && v <= 1.0)) return FAIL(in, "max_step = %g s must be in [1e-9, 1]", v);
                in->s.max_step = v;
            } else if (r == VR_CLIMIT) {
                if (!(v > 0.0 && v < 1.0)) return FAIL(in, "contact_limit = %g must be in (0, 1)", v);
                in->s.climit = v;
            } else if (r >= VR_X0 && r < VR_X0 + (fmi2ValueReference)md->n_dof) in->s.x0[r - VR_X0] = v;
            else in->s.v0[r - VR_V0] = v;
        } else if (r == VR_OMEGA_W || r == VR_OMEGA_NOM || r == VR_CLEARANCE) {
            return FAIL(in, "fmi2SetReal: reference %u is a constant", (unsigned)r);
        } else {
            return FAIL(in, "fmi2SetReal: unknown or read-only value reference %u", (unsigned)r);
        }
        if (in->s.phase_state == PH_INIT) in->s.init_dirty = 1;
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    Instance *in = (Instance *)c;
    size_t i;
    if (!in) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        if (vr[i] == VRI_TANGENT_REUSE) {
            if (!settable_parameter(in, "tangent_reuse")) return fmi2Error;
            if (value[i] < 1 || value[i] > TANGENT_REUSE_MAX)
                return FAIL(in, "tangent_reuse = %d must be in [1, %d] base steps", (int)value[i], TANGENT_REUSE_MAX);
            in->s.reuse = value[i];
            in->s.jage = 0;
            continue;
        }
        if (vr[i] != VRI_INIT_MODE) return FAIL(in, "fmi2SetInteger: reference %u is not settable", (unsigned)vr[i]);
        if (!settable_parameter(in, "init_mode")) return fmi2Error;
        if (value[i] < 0 || value[i] > 2)
            return FAIL(in, "init_mode = %d must be 0 (equilibrium), 1 (equilibrium + critical mode) "
                        "or 2 (x0, v0)", (int)value[i]);
        in->s.init_mode = value[i];
        if (in->s.phase_state == PH_INIT) in->s.init_dirty = 1;
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    Instance *in = (Instance *)c;
    size_t i;
    if (!in) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        if (vr[i] != VRB_ADAPTIVE) return FAIL(in, "fmi2SetBoolean: reference %u is not settable", (unsigned)vr[i]);
        if (in->s.phase_state == PH_ERROR || in->s.phase_state == PH_TERMINATED)
            return FAIL(in, "fmi2SetBoolean after an error or fmi2Terminate (call fmi2Reset)");
        in->s.adaptive = value[i] ? 1 : 0;
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    (void)vr; (void)value;
    if (!c) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    return FAIL((Instance *)c, "fmi2SetString: this FMU has no String variables");
}

/* ---------------------------------------------------------------------------------------- */
/* FMU state                                                                                */
/* ---------------------------------------------------------------------------------------- */
#define N_SCALARS (9 + 2 * NA_)
#define N_INTS 11

static size_t state_bytes(const ModelData *md)
{
    return 4 * sizeof(uint32_t) + N_SCALARS * sizeof(double) + N_INTS * sizeof(int32_t)
         + ((size_t)md->ns + 2 * (size_t)md->n_dof + NY) * sizeof(double);
}

static void pack_state(const Instance *in, unsigned char *p)
{
    const State *s = &in->s;
    uint32_t head[4] = {STATE_MAGIC, STATE_VERSION, (uint32_t)in->md.ns, (uint32_t)in->md.n_dof};
    double sc[N_SCALARS] = {s->time, s->t_start, s->omega, s->amp, s->phase, s->max_step, s->tol, s->climit, 0.0};
    memcpy(sc + 9, s->fc, sizeof s->fc);
    memcpy(sc + 9 + NA_, s->gamma, sizeof s->gamma);
    int32_t iv[N_INTS] = {s->init_mode, s->adaptive, s->k, s->level, s->contact, s->substeps, s->phase_state,
                          s->initialized, s->init_dirty, s->reuse, s->jage};
    memcpy(p, head, sizeof head); p += sizeof head;
    memcpy(p, sc, sizeof sc); p += sizeof sc;
    memcpy(p, iv, sizeof iv); p += sizeof iv;
    memcpy(p, s->z, sizeof(double) * in->md.ns); p += sizeof(double) * in->md.ns;
    memcpy(p, s->x0, sizeof(double) * in->md.n_dof); p += sizeof(double) * in->md.n_dof;
    memcpy(p, s->v0, sizeof(double) * in->md.n_dof); p += sizeof(double) * in->md.n_dof;
    memcpy(p, s->yj, sizeof s->yj);
}

static int unpack_state(Instance *in, const unsigned char *p, size_t size)
{
    State *s = &in->s;
    uint32_t head[4];
    double sc[N_SCALARS];
    int32_t iv[N_INTS];
    if (size != state_bytes(&in->md)) return 0;
    memcpy(head, p, sizeof head); p += sizeof head;
    if (head[0] != STATE_MAGIC || head[1] != STATE_VERSION || head[2] != (uint32_t)in->md.ns
        || head[3] != (uint32_t)in->md.n_dof)
        return 0;
    memcpy(sc, p, sizeof sc); p += sizeof sc;
    memcpy(iv, p, sizeof iv); p += sizeof iv;
    if (iv[2] < 0 || iv[2] >= in->md.n_basis || iv[3] < 0 || iv[3] > JMAX || iv[9] < 1 || iv[9] > TANGENT_REUSE_MAX)
        return 0;
    s->time = sc[0]; s->t_start = sc[1]; s->omega = sc[2]; s->amp = sc[3]; s->phase = sc[4];
    s->max_step = sc[5]; s->tol = sc[6]; s->climit = sc[7];
    memcpy(s->fc, sc + 9, sizeof s->fc);
    memcpy(s->gamma, sc + 9 + NA_, sizeof s->gamma);
    s->init_mode = iv[0]; s->adaptive = iv[1]; s->k = iv[2]; s->level = iv[3]; s->contact = iv[4];
    s->substeps = iv[5]; s->phase_state = iv[6]; s->initialized = iv[7]; s->init_dirty = iv[8];
    s->reuse = iv[9]; s->jage = iv[10];
    memcpy(s->z, p, sizeof(double) * in->md.ns); p += sizeof(double) * in->md.ns;
    memcpy(s->x0, p, sizeof(double) * in->md.n_dof); p += sizeof(double) * in->md.n_dof;
    memcpy(s->v0, p, sizeof(double) * in->md.n_dof); p += sizeof(double) * in->md.n_dof;
    memcpy(s->yj, p, sizeof s->yj);
    in->out_valid = 0;
    invalidate_levels(in);
    return 1;
}

typedef struct { size_t size; unsigned char data[1]; } Snapshot;

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    Instance *in = (Instance *)c;
    Snapshot *snap;
    size_t size;
    if (!in || !FMUstate) return fmi2Error;
    size = state_bytes(&in->md);
    snap = (Snapshot *)*FMUstate;
    if (!snap || snap->size != size) {
        free(snap);
        snap = (Snapshot *)malloc(sizeof(Snapshot) + size);
        if (!snap) return FAIL(in, "fmi2GetFMUstate: out of memory");
        snap->size = size;
    }
    pack_state(in, snap->data);
    *FMUstate = snap;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    Instance *in = (Instance *)c;
    Snapshot *snap = (Snapshot *)FMUstate;
    if (!in) return fmi2Error;
    if (!snap || !unpack_state(in, snap->data, snap->size))
        return FAIL(in, "fmi2SetFMUstate: not a state of this FMU");
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    (void)c;
    if (FMUstate) { free(*FMUstate); *FMUstate = NULL; }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    Snapshot *snap = (Snapshot *)FMUstate;
    if (!c || !snap || !size) return fmi2Error;
    *size = snap->size;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{
    Snapshot *snap = (Snapshot *)FMUstate;
    if (!c || !snap) return fmi2Error;
    if (size < snap->size) return FAIL((Instance *)c, "fmi2SerializeFMUstate: buffer of %lu bytes is too small",
                                       (unsigned long)size);
    memcpy(serializedState, snap->data, snap->size);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    Instance *in = (Instance *)c;
    Snapshot *snap;
    uint32_t head[4];
    if (!in || !FMUstate) return fmi2Error;
    if (size != state_bytes(&in->md)) return FAIL(in, "fmi2DeSerializeFMUstate: wrong size %lu", (unsigned long)size);
    memcpy(head, serializedState, sizeof head);
    if (head[0] != STATE_MAGIC || head[1] != STATE_VERSION || head[2] != (uint32_t)in->md.ns)
        return FAIL(in, "fmi2DeSerializeFMUstate: not a state of this FMU");
    snap = (Snapshot *)malloc(sizeof(Snapshot) + size);
    if (!snap) return FAIL(in, "fmi2DeSerializeFMUstate: out of memory");
    snap->size = size;
    memcpy(snap->data, serializedState, size);
    free(*FMUstate);
    *FMUstate = snap;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    if (!c) return fmi2Error;
    return FAIL((Instance *)c, "fmi2GetDirectionalDerivative is not provided (providesDirectionalDerivative=false)");
}

/* ---------------------------------------------------------------------------------------- */
/* Co-Simulation                                                                            */
/* ---------------------------------------------------------------------------------------- */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    if (!c) return fmi2Error;
    return FAIL((Instance *)c, "input derivatives are not supported (canInterpolateInputs=false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    if (!c) return fmi2Error;
    return FAIL((Instance *)c, "output derivatives are not supported (maxOutputDerivativeOrder=0)");
}

static void switch_basis(Instance *in)
{
    const ModelData *md = &in->md;
    int k = nearest_basis(md, in->s.omega);
    double *w = in->wfull + 3 * md->n_dof;
    if (k == in->s.k) return;
    if (fabs(in->s.omega - md->basis[k].speed) >= 0.8 * fabs(in->s.omega - md->basis[in->s.k].speed)) return;
    full_state(in, &md->basis[in->s.k], in->s.z, w);
    modal_state(in, &md->basis[k], w, in->s.z);
    logmsg(in, fmi2OK, LOG_EVENTS, "t = %.9g s: Omega = %.9g rad/s, modal basis %d (%.9g rad/s) -> %d (%.9g rad/s)",
           in->s.time, in->s.omega, in->s.k, md->basis[in->s.k].speed, k, md->basis[k].speed);
    in->s.k = k;
    invalidate_levels(in);
}

static fmi2Status contact_error(Instance *in, int b, double eps, double t, const char *how)
{
    in->s.contact = 1;
    in->s.phase_state = PH_ERROR;
    in->out_valid = 0;
    return FAIL(in, "t = %.9g s: journal %d reached the bearing wall (eccentricity ratio %.6g; %s)",
                t, b + 1, eps, how);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Instance *in = (Instance *)c;
    const ModelData *md;
    const Basis *B;
    double H = communicationStepSize, t0 = currentCommunicationPoint, hb, err, ynew[NY];
    long nb, ib;
    const long units = 1L << JMAX;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!in) return fmi2Error;
    md = &in->md;
    if (in->s.phase_state != PH_STEP) return FAIL(in, "fmi2DoStep outside step mode");
    if (!(H > 0.0) || !isfinite(H)) return FAIL(in, "fmi2DoStep: communication step %g s must be > 0", H);
    if (fabs(t0 - in->s.time) > 1e-9 * (1.0 + fabs(t0)))
        return FAIL(in, "fmi2DoStep: communication point %.12g s does not match the FMU time %.12g s",
                    t0, in->s.time);
    switch_basis(in);
    B = &md->basis[in->s.k];
    nb = (long)ceil(H / in->s.max_step * (1.0 - 1e-12));
    if (nb < 1) nb = 1;
    if (nb > 100000000L) return FAIL(in, "fmi2DoStep: %g s / max_step %g s needs too many steps", H, in->s.max_step);
    hb = H / (double)nb;
    if (hb != in->lev_hb || in->lev_k != in->s.k) {
        invalidate_levels(in);
        in->lev_hb = hb;
        in->lev_k = in->s.k;
    }
    in->s.substeps = 0;
    in->out_valid = 0;
    for (ib = 0; ib < nb; ib++) {
        long done = 0;
        if (!in->s.adaptive) in->s.level = 0;
        while (done < units) {
            const int j = in->s.level;
            const Level *L = get_level(in, B, j, hb);
            int bad = -1, b, ok;
            double *tmp;
            ok = ros_step(in, B, L, ynew, &err, &bad);
            if (!ok || (in->s.adaptive && err > in->s.tol)) {
                if (j < JMAX) { in->s.level = j + 1; continue; }
                if (!ok && bad >= 0)
                    return contact_error(in, bad, 1.0, t0 + (ib + (double)done / units) * hb,
                                         "a stage left the clearance at the smallest internal step");
                in->s.phase_state = PH_ERROR;
                return FAIL(in, "t = %.9g s: the integration failed at the smallest internal step %g s "
                            "(error estimate %g of tolerance %g)", t0 + (ib + (double)done / units) * hb,
                            L->h, err, in->s.tol);
            }
            tmp = in->s.z; in->s.z = in->znew; in->znew = tmp;
            done += 1L << (JMAX - j);
            in->s.substeps++;
            in->s.time = t0 + (ib + (double)done / units) * hb;
            for (b = 0; b < NB; b++) {
                double e = ecc(md, ynew, b);
                if (e >= in->s.climit) return contact_error(in, b, e, in->s.time, "contact_limit reached");
            }
            if (in->s.adaptive && j > 0 && err * 16.0 < in->s.tol && done % (1L << (JMAX - j + 1)) == 0)
                in->s.level = j - 1;
        }
    }
    in->s.time = t0 + H;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    if (!c) return fmi2Error;
    return FAIL((Instance *)c, "fmi2CancelStep: doStep is synchronous, there is nothing to cancel");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    Instance *in = (Instance *)c;
    if (!in) return fmi2Error;
    if (s == fmi2DoStepStatus) { *value = in->s.phase_state == PH_ERROR ? fmi2Error : fmi2OK; return fmi2OK; }
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    Instance *in = (Instance *)c;
    if (!in) return fmi2Error;
    if (s == fmi2LastSuccessfulTime) { *value = in->s.time; return fmi2OK; }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s; (void)value;
    return c ? fmi2Discard : fmi2Error;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    Instance *in = (Instance *)c;
    if (!in) return fmi2Error;
    if (s == fmi2Terminated) { *value = fmi2False; return fmi2OK; }
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s; (void)value;
    return c ? fmi2Discard : fmi2Error;
}
