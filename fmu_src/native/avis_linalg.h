/* Dense linear algebra for the avis native FMUs: row-major double matrices.
 *
 * Only what the model core needs: products, LU with partial pivoting (the rule
 * numpy.linalg.solve applies: a pivot that is exactly zero means singular), the matrix
 * exponential (Pade with scaling and squaring, Al-Mohy & Higham 2009) and the extreme
 * eigenvalues of a symmetric matrix (cyclic Jacobi).
 */
#ifndef AVIS_LINALG_H
#define AVIS_LINALG_H

#include <stddef.h>

/* C (r x c) = A (r x k) B (k x c); C must not alias A or B. */
void avis_matmul(int r, int k, int c, const double *A, const double *B, double *C);

/* LU factorisation in place with partial pivoting; piv[i] is the row swapped into i.
 * Returns -1 on success, else the index of the first exactly zero (or non-finite) pivot. */
int avis_lu_factor(int n, double *A, int *piv);

/* Solve (LU) X = B in place for B (n x ncols). */
void avis_lu_solve(int n, const double *LU, const int *piv, double *B, int ncols);

/* E = expm(A) for A (n x n): Pade approximant with scaling and squaring, the degree and
 * scaling chosen as Al-Mohy & Higham 2009 (scipy.linalg.expm's choice). work must hold
 * 9 n^2 + 2 n doubles, ipiv n ints. */
void avis_expm(int n, const double *A, double *E, double *work, int *ipiv);

/* Smallest and largest eigenvalue of the symmetric part of A (n x n); work: n^2 doubles. */
void avis_sym_eig_range(int n, const double *A, double *work, double *lo, double *hi);

#endif
