/* Dense linear algebra for the avis native FMUs (see avis_linalg.h). */
#include "avis_linalg.h"

#include <math.h>
#include <string.h>

void avis_matmul(int r, int k, int c, const double *A, const double *B, double *C) {
    for (int i = 0; i < r; i++) {
        double *Ci = C + (size_t)i * c;
        for (int j = 0; j < c; j++) Ci[j] = 0.0;
        for (int l = 0; l < k; l++) {
            const double a = A[(size_t)i * k + l];
            if (a == 0.0) continue;
            const double *Bl = B + (size_t)l * c;
            for (int j = 0; j < c; j++) Ci[j] += a * Bl[j];
        }
    }
}

int avis_lu_factor(int n, double *A, int *piv) {
    for (int col = 0; col < n; col++) {
        int best = col;
        double big = fabs(A[(size_t)col * n + col]);
        for (int i = col + 1; i < n; i++) {
            double v = fabs(A[(size_t)i * n + col]);
            if (v > big) { big = v; best = i; }
        }
        piv[col] = best;
        if (!(big > 0.0) || !isfinite(big)) return col;
        if (best != col) {
            for (int j = 0; j < n; j++) {
                double t = A[(size_t)col * n + j];
                A[(size_t)col * n + j] = A[(size_t)best * n + j];
                A[(size_t)best * n + j] = t;
            }
        }
        const double d = A[(size_t)col * n + col];
        for (int i = col + 1; i < n; i++) {
            double *Ai = A + (size_t)i * n;
            const double f = Ai[col] / d;
            Ai[col] = f;
            if (f == 0.0) continue;
            const double *Ac = A + (size_t)col * n;
            for (int j = col + 1; j < n; j++) Ai[j] -= f * Ac[j];
        }
    }
    return -1;
}

void avis_lu_solve(int n, const double *LU, const int *piv, double *B, int ncols) {
    for (int i = 0; i < n; i++) {
        if (piv[i] != i) {
            double *a = B + (size_t)i * ncols, *b = B + (size_t)piv[i] * ncols;
            for (int j = 0; j < ncols; j++) { double t = a[j]; a[j] = b[j]; b[j] = t; }
        }
    }
    for (int i = 0; i < n; i++) {           /* L y = b (unit diagonal) */
        double *Bi = B + (size_t)i * ncols;
        for (int l = 0; l < i; l++) {
            const double f = LU[(size_t)i * n + l];
            if (f == 0.0) continue;
            const double *Bl = B + (size_t)l * ncols;
            for (int j = 0; j < ncols; j++) Bi[j] -= f * Bl[j];
        }
    }
    for (int i = n - 1; i >= 0; i--) {      /* U x = y */
        double *Bi = B + (size_t)i * ncols;
        for (int l = i + 1; l < n; l++) {
            const double f = LU[(size_t)i * n + l];
            if (f == 0.0) continue;
            const double *Bl = B + (size_t)l * ncols;
            for (int j = 0; j < ncols; j++) Bi[j] -= f * Bl[j];
        }
        const double d = LU[(size_t)i * n + i];
        for (int j = 0; j < ncols; j++) Bi[j] /= d;
    }
}

static double norm1(int n, const double *A) {
    double best = 0.0;
    for (int j = 0; j < n; j++) {
        double s = 0.0;
        for (int i = 0; i < n; i++) s += fabs(A[(size_t)i * n + j]);
        if (s > best) best = s;
    }
    return best;
}

/* Pade coefficients b_0..b_m of degree m (Higham 2005, Table 2.3). */
static const double PADE3[] = {120.0, 60.0, 12.0, 1.0};
static const double PADE5[] = {30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0};
static const double PADE7[] = {17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0,
                               56.0, 1.0};
static const double PADE9[] = {17643225600.0, 8821612800.0, 2075673600.0, 302702400.0,
                               30270240.0, 2162160.0, 110880.0, 3960.0, 90.0, 1.0};
static const double PADE13[] = {64764752532480000.0, 32382376266240000.0,
                                7771770303897600.0, 1187353796428800.0, 129060195264000.0,
                                10559470521600.0, 670442572800.0, 33522128640.0,
                                1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0};
/* Al-Mohy & Higham 2009, Algorithm 5.1 (the choice scipy.linalg.expm makes): theta_m for
 * m = 3, 5, 7, 9, 13, and the constants of the backward-error bound ell(A, m). */
static const double THETA[] = {1.495585217958292e-2, 2.539398330063230e-1,
                               9.504178996162932e-1, 2.097847961257068e0, 4.25};
static const double ELL[] = {1.1191048088221578e-11, 1.1167770708198077e-06,
                             4.9826124310493469e-01, 6.5662862500000000e+05,
                             1.2573361865339437e+19};

/* v <- |A|^T v, `times` times (v, w: n each; the result ends in v). */
static void spin(int n, const double *A, double *v, double *w, int times) {
    for (int t = 0; t < times; t++) {
        for (int j = 0; j < n; j++) w[j] = 0.0;
        for (int i = 0; i < n; i++) {
            const double vi = v[i];
            for (int j = 0; j < n; j++) w[j] += fabs(A[(size_t)i * n + j]) * vi;
        }
        memcpy(v, w, (size_t)n * sizeof(double));
    }
}

static double vmax(int n, const double *v) {
    double m = 0.0;
    for (int i = 0; i < n; i++) if (v[i] > m) m = v[i];
    return m;
}

/* ell(A, m) of Al-Mohy & Higham from ||  |A|^(2m+1) ||_1 (exact: spun from ones). */
static int ell(double power_norm, double normA, double coeff, int m) {
    if (!(normA > 0.0) || !(power_norm > 0.0)) return 0;
    const double value = ceil(log2(power_norm / normA / coeff) / (2 * m));
    return value > 0.0 ? (int)value : 0;
}

void avis_expm(int n, const double *A, double *E, double *work, int *ipiv) {
    const size_t nn = (size_t)n * n;
    if (n == 0) return;
    double *A1 = work, *A2 = work + nn, *A4 = work + 2 * nn, *A6 = work + 3 * nn;
    double *P = work + 4 * nn, *U = work + 5 * nn, *V = work + 6 * nn, *T = work + 7 * nn,
           *Q = work + 8 * nn, *v = work + 9 * nn, *w = v + n;
    memcpy(A1, A, nn * sizeof(double));
    for (int i = 0; i < n; i++) v[i] = 1.0;
    spin(n, A1, v, w, 1);
    double normA = vmax(n, v);
    avis_matmul(n, n, n, A1, A1, A2);
    avis_matmul(n, n, n, A2, A2, A4);
    avis_matmul(n, n, n, A4, A2, A6);
    const double d4 = pow(norm1(n, A4), 0.25), d6 = pow(norm1(n, A6), 1.0 / 6.0);
    const double eta1 = fmax(d4, d6);
    int m = 13, s = 0;
    const double *b = PADE13;
    spin(n, A1, v, w, 6);                                       /* |A|^7 */
    if (eta1 < THETA[0] && ell(vmax(n, v), normA, ELL[0], 3) == 0) { m = 3; b = PADE3; }
    if (m == 13) {
        spin(n, A1, v, w, 4);                                   /* |A|^11 */
        if (eta1 < THETA[1] && ell(vmax(n, v), normA, ELL[1], 5) == 0) { m = 5; b = PADE5; }
    }
    double d8 = 0.0;
    if (m == 13) {
        avis_matmul(n, n, n, A4, A4, P);
        d8 = pow(norm1(n, P), 0.125);
        const double eta2 = fmax(d6, d8);
        spin(n, A1, v, w, 4);                                   /* |A|^15 */
        if (eta2 < THETA[2] && ell(vmax(n, v), normA, ELL[2], 7) == 0) { m = 7; b = PADE7; }
        if (m == 13) {
            spin(n, A1, v, w, 4);                               /* |A|^19 */
            if (eta2 < THETA[3] && ell(vmax(n, v), normA, ELL[3], 9) == 0) { m = 9; b = PADE9; }
        }
        if (m == 13) {
            avis_matmul(n, n, n, A6, A4, T);
            const double d10 = pow(norm1(n, T), 0.1);
            const double eta4 = fmin(eta2, fmax(d8, d10));
            const double sv = ceil(log2(eta4 / THETA[4]));
            s = sv > 0.0 ? (int)sv : 0;
            const double scale = ldexp(1.0, -s);
            for (int i = 0; i < n; i++) v[i] *= ldexp(1.0, -19 * s);
            normA *= scale;
            for (size_t i = 0; i < nn; i++) T[i] = A1[i] * scale;  /* |A| 2^-s */
            spin(n, T, v, w, 8);                                 /* |A 2^-s|^27 */
            s += ell(vmax(n, v), normA, ELL[4], 13);
        }
    }
    if (s) {
        const double s1 = ldexp(1.0, -s), s2 = ldexp(1.0, -2 * s), s4 = ldexp(1.0, -4 * s),
                     s6 = ldexp(1.0, -6 * s);
        for (size_t i = 0; i < nn; i++) {
            A1[i] *= s1; A2[i] *= s2; A4[i] *= s4; A6[i] *= s6;
        }
    }
    /* U (odd part) and V (even part) of the Pade approximant */
    if (m == 13) {
        for (size_t i = 0; i < nn; i++) T[i] = b[13] * A6[i] + b[11] * A4[i] + b[9] * A2[i];
        avis_matmul(n, n, n, A6, T, P);
        for (size_t i = 0; i < nn; i++) P[i] += b[7] * A6[i] + b[5] * A4[i] + b[3] * A2[i];
        for (int i = 0; i < n; i++) P[(size_t)i * n + i] += b[1];
        avis_matmul(n, n, n, A1, P, U);
        for (size_t i = 0; i < nn; i++) T[i] = b[12] * A6[i] + b[10] * A4[i] + b[8] * A2[i];
        avis_matmul(n, n, n, A6, T, V);
        for (size_t i = 0; i < nn; i++) V[i] += b[6] * A6[i] + b[4] * A4[i] + b[2] * A2[i];
        for (int i = 0; i < n; i++) V[(size_t)i * n + i] += b[0];
    } else {
        const double *pw[5] = {NULL, A2, A4, A6, NULL};
        if (m == 9) { avis_matmul(n, n, n, A4, A4, P); pw[4] = P; }
        for (size_t i = 0; i < nn; i++) { T[i] = 0.0; V[i] = 0.0; }
        for (int i = 0; i < n; i++) {
            T[(size_t)i * n + i] = b[1];
            V[(size_t)i * n + i] = b[0];
        }
        for (int k = 1; 2 * k <= m; k++)
            for (size_t i = 0; i < nn; i++) {
                T[i] += b[2 * k + 1] * pw[k][i];
                V[i] += b[2 * k] * pw[k][i];
            }
        avis_matmul(n, n, n, A1, T, U);
    }
    /* E = I + 2 (V - U)^-1 U */
    for (size_t i = 0; i < nn; i++) { Q[i] = V[i] - U[i]; E[i] = U[i]; }
    if (avis_lu_factor(n, Q, ipiv) >= 0) {
        for (size_t i = 0; i < nn; i++) E[i] = NAN;
        return;
    }
    avis_lu_solve(n, Q, ipiv, E, n);
    for (size_t i = 0; i < nn; i++) E[i] *= 2.0;
    for (int i = 0; i < n; i++) E[(size_t)i * n + i] += 1.0;
    for (int k = 0; k < s; k++) {
        avis_matmul(n, n, n, E, E, T);
        memcpy(E, T, nn * sizeof(double));
    }
}

void avis_sym_eig_range(int n, const double *A, double *work, double *lo, double *hi) {
    double *S = work;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++)
            S[(size_t)i * n + j] = 0.5 * (A[(size_t)i * n + j] + A[(size_t)j * n + i]);
    for (int sweep = 0; sweep < 100; sweep++) {
        double off = 0.0, total = 0.0;
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                double v = S[(size_t)i * n + j] * S[(size_t)i * n + j];
                total += v;
                if (i != j) off += v;
            }
        if (off <= 1e-30 * total) break;
        for (int p = 0; p < n - 1; p++) {
            for (int q = p + 1; q < n; q++) {
                const double apq = S[(size_t)p * n + q];
                if (apq == 0.0) continue;
                const double app = S[(size_t)p * n + p], aqq = S[(size_t)q * n + q];
                const double theta = (aqq - app) / (2.0 * apq);
                const double t = (theta >= 0 ? 1.0 : -1.0)
                                 / (fabs(theta) + sqrt(theta * theta + 1.0));
                const double c = 1.0 / sqrt(t * t + 1.0), s = t * c;
                for (int k = 0; k < n; k++) {  /* S <- J^T S J */
                    const double skp = S[(size_t)k * n + p], skq = S[(size_t)k * n + q];
                    S[(size_t)k * n + p] = c * skp - s * skq;
                    S[(size_t)k * n + q] = s * skp + c * skq;
                }
                for (int k = 0; k < n; k++) {
                    const double spk = S[(size_t)p * n + k], sqk = S[(size_t)q * n + k];
                    S[(size_t)p * n + k] = c * spk - s * sqk;
                    S[(size_t)q * n + k] = s * spk + c * sqk;
                }
            }
        }
    }
    double mn = INFINITY, mx = -INFINITY;
    for (int i = 0; i < n; i++) {
        const double d = S[(size_t)i * n + i];
        if (d < mn) mn = d;
        if (d > mx) mx = d;
    }
    *lo = mn;
    *hi = mx;
}
