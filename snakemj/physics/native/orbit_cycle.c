/* RK4 over one cycle of the 3-state orbit ODE with its variational equation,
 * and the Newton shooting that finds the periodic orbit.
 *
 * The compiled twins of snakemj.physics.orbit._cycle_numpy and _newton_numpy, operation
 * for operation: xi' = J(xi) xi + b - q(xi) with J = A + dq/dxi, advanced together with
 * the monodromy columns Phi (X = [xi | Phi], 3 x 4) by one product J X per stage; a
 * "light" cycle advances xi alone (the same numbers as the first column of a full one).
 * Gaits are independent; the caller passes C-contiguous float64 arrays:
 *   A (B, 2S+1, 3, 3), b (B, 2S+1, 3), xi0 (B, 3), h (B).
 */
#include <math.h>
#include <stddef.h>

/* One cycle of gait data Ag, bg from x0; Phi is written only when full. Always inlined
 * with a constant `full`, so that each form's loops have fixed bounds. */
static inline __attribute__((always_inline)) void cycle(long S, const double *Ag, const double *bg, const double *x0, double hh,
                  int full, double *xT, double *Phi, double *xs)
{
    static const double cs[4] = {0.0, 0.5, 0.5, 1.0};
    static const double ws[4] = {1.0, 2.0, 2.0, 1.0};
    const int cols = full ? 4 : 1;
    double X[3][4], Y[3][4], F[3][4], acc[3][4], J[3][3];
    for (int i = 0; i < 3; ++i) {
        X[i][0] = x0[i];
        for (int j = 1; j < 4; ++j) X[i][j] = (i == j - 1) ? 1.0 : 0.0;
        xs[i] = X[i][0];
    }
    for (long k = 0; k < S; ++k) {
        const long st[4] = {2 * k, 2 * k + 1, 2 * k + 1, 2 * k + 2};
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < cols; ++j) acc[i][j] = 0.0;
        for (int s = 0; s < 4; ++s) {
            const double ch = cs[s] * hh;
            for (int i = 0; i < 3; ++i)
                for (int j = 0; j < cols; ++j) Y[i][j] = s ? X[i][j] + ch * F[i][j] : X[i][j];
            const double ux = Y[0][0], uy = Y[1][0], r = Y[2][0];
            const double *Ak = Ag + st[s] * 9;
            for (int i = 0; i < 3; ++i)
                for (int j = 0; j < 3; ++j) J[i][j] = Ak[i * 3 + j];
            J[0][1] += r;
            J[0][2] += uy;
            J[1][0] -= r;
            J[1][2] -= ux;
            for (int i = 0; i < 3; ++i)
                for (int j = 0; j < cols; ++j) {
                    double v = J[i][0] * Y[0][j];
                    v += J[i][1] * Y[1][j];
                    v += J[i][2] * Y[2][j];
                    F[i][j] = v;
                }
            const double *bk = bg + st[s] * 3;
            for (int i = 0; i < 3; ++i) F[i][0] += bk[i];
            F[0][0] -= r * uy;
            F[1][0] += r * ux;
            for (int i = 0; i < 3; ++i)
                for (int j = 0; j < cols; ++j) acc[i][j] += ws[s] * F[i][j];
        }
        const double h6 = hh / 6.0;
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < cols; ++j) X[i][j] += h6 * acc[i][j];
        for (int i = 0; i < 3; ++i) xs[(k + 1) * 3 + i] = X[i][0];
    }
    for (int i = 0; i < 3; ++i) {
        xT[i] = X[i][0];
        if (full)
            for (int j = 0; j < 3; ++j) Phi[i * 3 + j] = X[i][j + 1];
    }
}

void orbit_cycle(long B, long S, const double *A, const double *b, const double *xi0,
                 const double *h, double *xT, double *Phi, double *xis)
{
    const long stages = 2 * S + 1;
    for (long g = 0; g < B; ++g)
        cycle(S, A + (size_t)g * stages * 9, b + (size_t)g * stages * 3, xi0 + g * 3, h[g], 1,
              xT + g * 3, Phi + g * 9, xis + (size_t)g * (S + 1) * 3);
}

/* Solve M d = r (3 x 3) by Gaussian elimination with partial pivoting; 1 if singular. */
static int solve3(const double *Min, const double *r, double *d)
{
    double M[3][4];
    for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) M[i][j] = Min[i * 3 + j];
        M[i][3] = r[i];
    }
    for (int c = 0; c < 3; ++c) {
        int p = c;
        for (int i = c + 1; i < 3; ++i)
            if (fabs(M[i][c]) > fabs(M[p][c])) p = i;
        if (M[p][c] == 0.0) return 1;
        if (p != c)
            for (int j = 0; j < 4; ++j) {
                const double t = M[c][j];
                M[c][j] = M[p][j];
                M[p][j] = t;
            }
        for (int i = c + 1; i < 3; ++i) {
            const double f = M[i][c] / M[c][c];
            for (int j = c; j < 4; ++j) M[i][j] -= f * M[c][j];
        }
    }
    for (int i = 2; i >= 0; --i) {
        double v = M[i][3];
        for (int j = i + 1; j < 3; ++j) v -= M[i][j] * d[j];
        d[i] = v / M[i][i];
    }
    return 0;
}

/* max |r_i| over three numbers, NaN if any is NaN (as numpy's max). */
static double maxabs3(const double *r)
{
    double m = 0.0;
    for (int i = 0; i < 3; ++i) {
        if (isnan(r[i])) return NAN;
        if (fabs(r[i]) > m) m = fabs(r[i]);
    }
    return m;
}

/* Newton shooting per gait: x (B, 3) in and out, residual max |xi(T) - xi(0)| (B),
 * xi at every step of the last cycle (B, S+1, 3), and the full and light cycles spent
 * (B, 2). The first cycle is full; a step taken from a residual below light_below is
 * checked by a light cycle and, if one more is needed, taken with the last full
 * cycle's monodromy matrix (a chord step). At most `iterations` steps.
 */
void orbit_newton(long B, long S, const double *A, const double *b, const double *h,
                  double tol, double light_below, long iterations, double *x, double *res,
                  double *xis, double *cycles)
{
    const long stages = 2 * S + 1;
    for (long g = 0; g < B; ++g) {
        const double *Ag = A + (size_t)g * stages * 9, *bg = b + (size_t)g * stages * 3;
        double *xg = x + g * 3, *xs = xis + (size_t)g * (S + 1) * 3;
        double xT[3], Phi[9], r[3], d[3], J[9];
        long full = 1, light = 0;
        cycle(S, Ag, bg, xg, h[g], 1, xT, Phi, xs);
        for (int i = 0; i < 3; ++i) r[i] = xT[i] - xg[i];
        double rn = maxabs3(r);
        for (long it = 0; it < iterations && rn >= tol; ++it) {
            for (int i = 0; i < 9; ++i) J[i] = Phi[i] - (i % 4 == 0 ? 1.0 : 0.0);
            if (solve3(J, r, d)) break;
            for (int i = 0; i < 3; ++i) xg[i] -= d[i];
            const int is_full = rn >= light_below;
            if (is_full)
                cycle(S, Ag, bg, xg, h[g], 1, xT, Phi, xs);
            else
                cycle(S, Ag, bg, xg, h[g], 0, xT, Phi, xs);
            full += is_full;
            light += !is_full;
            for (int i = 0; i < 3; ++i) r[i] = xT[i] - xg[i];
            rn = maxabs3(r);
        }
        res[g] = rn;
        cycles[g * 2] = (double)full;
        cycles[g * 2 + 1] = (double)light;
    }
}
