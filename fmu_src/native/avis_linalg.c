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

/* Pade coefficients b_0..b_m of degree m (Higham 2005, Table 2.3 / scipy). */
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
/* theta_m: the largest 1-norm for which degree m is accurate to double precision. */
static const double THETA[] = {1.495585217958292e-2, 2.539398330063230e-1,
                               9.504178996162932e-1, 2.097847961257068e0,
                               5.371920351148152e0};

void avis_expm(int n, const double *A, double *E, double *work, int *ipiv) {
    const size_t nn = (size_t)n * n;
    if (n == 0) return;
    double *As = work, *A2 = work + nn, *A4 = work + 2 * nn, *A6 = work + 3 * nn;
    double *U = work + 4 * nn, *V = work + 5 * nn, *T = work + 6 * nn, *P = work + 7 * nn,
           *Q = work + 8 * nn;
    const double nrm = norm1(n, A);
    const double *b = NULL;
    int m = 13, s = 0;
    if (nrm <= THETA[0]) { b = PADE3; m = 3; }
    else if (nrm <= THETA[1]) { b = PADE5; m = 5; }
    else if (nrm <= THETA[2]) { b = PADE7; m = 7; }
    else if (nrm <= THETA[3]) { b = PADE9; m = 9; }
    else {
        b = PADE13;
        m = 13;
        if (nrm > THETA[4]) s = (int)ceil(log2(nrm / THETA[4]));
        if (s < 0) s = 0;
    }
    const double scale = ldexp(1.0, -s);
    for (size_t i = 0; i < nn; i++) As[i] = A[i] * scale;
    avis_matmul(n, n, n, As, As, A2);
    memset(U, 0, nn * sizeof(double));
    memset(V, 0, nn * sizeof(double));
    if (m < 13) {
        /* U = A * sum_k b_{2k+1} A^{2k}, V = sum_k b_{2k} A^{2k} */
        double *Pk = A4;  /* current even power */
        for (size_t i = 0; i < nn; i++) Pk[i] = 0.0;
        for (int i = 0; i < n; i++) Pk[(size_t)i * n + i] = 1.0;
        for (int k = 0; 2 * k <= m; k++) {
            for (size_t i = 0; i < nn; i++) {
                V[i] += b[2 * k] * Pk[i];
                if (2 * k + 1 <= m) U[i] += b[2 * k + 1] * Pk[i];
            }
            if (2 * k + 2 <= m) {
                avis_matmul(n, n, n, Pk, A2, A6);
                memcpy(Pk, A6, nn * sizeof(double));
            }
        }
        memcpy(T, U, nn * sizeof(double));
        avis_matmul(n, n, n, As, T, U);
    } else {
        avis_matmul(n, n, n, A2, A2, A4);
        avis_matmul(n, n, n, A4, A2, A6);
        /* U = A [A6 (b13 A6 + b11 A4 + b9 A2) + b7 A6 + b5 A4 + b3 A2 + b1 I] */
        for (size_t i = 0; i < nn; i++) T[i] = b[13] * A6[i] + b[11] * A4[i] + b[9] * A2[i];
        avis_matmul(n, n, n, A6, T, P);
        for (size_t i = 0; i < nn; i++) P[i] += b[7] * A6[i] + b[5] * A4[i] + b[3] * A2[i];
        for (int i = 0; i < n; i++) P[(size_t)i * n + i] += b[1];
        avis_matmul(n, n, n, As, P, U);
        /* V = A6 (b12 A6 + b10 A4 + b8 A2) + b6 A6 + b4 A4 + b2 A2 + b0 I */
        for (size_t i = 0; i < nn; i++) T[i] = b[12] * A6[i] + b[10] * A4[i] + b[8] * A2[i];
        avis_matmul(n, n, n, A6, T, V);
        for (size_t i = 0; i < nn; i++) V[i] += b[6] * A6[i] + b[4] * A4[i] + b[2] * A2[i];
        for (int i = 0; i < n; i++) V[(size_t)i * n + i] += b[0];
    }
    /* (V - U) E = (V + U) */
    for (size_t i = 0; i < nn; i++) { Q[i] = V[i] - U[i]; E[i] = V[i] + U[i]; }
    if (avis_lu_factor(n, Q, ipiv) >= 0) {
        for (size_t i = 0; i < nn; i++) E[i] = NAN;
        return;
    }
    avis_lu_solve(n, Q, ipiv, E, n);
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
