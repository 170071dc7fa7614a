/* The perfect-tracking model of eq. 4 row by row: the compiled twins of
 * snakemj.physics.analytic.kinematic_affine and kinematic_rhs, and of
 * snakemj.physics.coulomb.kinematic_rhs (law C_reg in place of the viscous law).
 *
 * Each row is one gait at one time, with its prescribed shape (phi, phi', phi'')
 * and the robot's constant matrices (row-major, C-contiguous float64):
 *   T (n, n-1): theta = theta_0 e + T phi;  N (n, n): eq. 11;  H (n, n): eq. 7;
 *   P (n-1, n): (D D')^-1 D, maps a link-torque residual to the joint torques;
 *   k = {link inertia, c_t, c_n, c_rot, total mass}.
 * cos(theta_i - theta_j) and sin(theta_i - theta_j) come from the links' own sines and
 * cosines (n of each per row instead of n^2), which moves the last bits against numpy.
 * Rows are independent: a row's result does not depend on the batch it is in.
 */
#include <math.h>
#include <stddef.h>

#define NMAX 64

typedef struct {
    long n;
    const double *T, *N, *H, *P;
    double I, ct, cn, crot, mass;
} Chain;

static Chain chain(long n, const double *T, const double *N, const double *H, const double *P,
                   const double *k)
{
    Chain c = {n, T, N, H, P, k[0], k[1], k[2], k[3], k[4]};
    return c;
}

/* x = T phi (n from n-1). */
static void shape_angles(const Chain *c, const double *phi, double *x)
{
    const long n = c->n;
    for (long i = 0; i < n; ++i) {
        double v = 0.0;
        for (long j = 0; j < n - 1; ++j) v += c->T[i * (n - 1) + j] * phi[j];
        x[i] = v;
    }
}

/* Viscous friction (eq. 18-19) at link rates td and centre-of-mass velocity (wx, wy):
 * the summed force (fx, fy), each link's torque c_rot td_i - (L' f)_i into tau (if not
 * NULL) and their sum, and the power dissipated. td NULL: the links do not turn.
 */
static void friction(const Chain *c, const double *sn, const double *cs, const double *td,
                     double wx, double wy, double *fx_sum, double *fy_sum, double *tau,
                     double *rot, double *dissipated)
{
    const long n = c->n;
    double xd[NMAX], yd[NMAX], fx[NMAX], fy[NMAX];
    double sx = 0.0, sy = 0.0, r = 0.0, d = 0.0;
    for (long i = 0; i < n; ++i) {
        double px = 0.0, py = 0.0;
        for (long j = 0; td && j < n; ++j) {
            px += c->N[i * n + j] * sn[j] * td[j];
            py += c->N[i * n + j] * cs[j] * td[j];
        }
        xd[i] = wx + px;
        yd[i] = wy - py;
        const double vt = cs[i] * xd[i] + sn[i] * yd[i];
        const double vn = -sn[i] * xd[i] + cs[i] * yd[i];
        fx[i] = -(c->ct * vt * cs[i] - c->cn * vn * sn[i]);
        fy[i] = -(c->ct * vt * sn[i] + c->cn * vn * cs[i]);
        sx += fx[i];
        sy += fy[i];
        d -= fx[i] * xd[i] + fy[i] * yd[i];
        if (td) d += c->crot * td[i] * td[i];
    }
    for (long i = 0; i < n; ++i) {
        double gx = 0.0, gy = 0.0;
        for (long k = 0; k < n; ++k) {
            gx += c->N[k * n + i] * fx[k];
            gy += c->N[k * n + i] * fy[k];
        }
        const double t = (td ? c->crot * td[i] : 0.0) - (sn[i] * gx - cs[i] * gy);
        if (tau) tau[i] = t;
        r += t;
    }
    *fx_sum = sx;
    *fy_sum = sy;
    *rot = r;
    *dissipated = d;
}

/* Law C_reg (snakemj.physics.coulomb.link_friction) at link rates td and centre-of-mass
 * velocity (wx, wy), law = {mu_t, mu_n, mu_r, normal force, mu_max v_reg}: as friction(),
 * with each link's torque -(generalised friction force)_i, the torsional torque included.
 * The operations are numpy's, in its order.
 */
static void coulomb_friction(const Chain *c, const double *law, const double *sn,
                             const double *cs, const double *td, double wx, double wy,
                             double *fx_sum, double *fy_sum, double *tau, double *rot,
                             double *dissipated)
{
    const long n = c->n;
    const double mt2 = law[0] * law[0], mn2 = law[1] * law[1], mr2 = law[2] * law[2];
    const double normal = law[3], eps = law[4];
    double fx[NMAX], fy[NMAX], tq[NMAX];
    double sx = 0.0, sy = 0.0, r = 0.0, d = 0.0;
    for (long i = 0; i < n; ++i) {
        double px = 0.0, py = 0.0;
        for (long j = 0; j < n; ++j) {
            px += c->N[i * n + j] * sn[j] * td[j];
            py += c->N[i * n + j] * cs[j] * td[j];
        }
        const double xd = wx + px, yd = wy - py;
        const double vt = cs[i] * xd + sn[i] * yd, vn = cs[i] * yd - sn[i] * xd;
        const double at = mt2 * vt, an = mn2 * vn, ar = mr2 * td[i];
        const double root = sqrt(at * vt + an * vn + ar * td[i] + eps * eps);
        const double scale = root > 0.0 ? normal / root : 0.0;
        const double ft = -at * scale, fn = -an * scale;
        fx[i] = cs[i] * ft - sn[i] * fn;
        fy[i] = sn[i] * ft + cs[i] * fn;
        tq[i] = -ar * scale;
        sx += fx[i];
        sy += fy[i];
        d -= fx[i] * xd + fy[i] * yd + tq[i] * td[i];
    }
    for (long i = 0; i < n; ++i) {
        double gx = 0.0, gy = 0.0;
        for (long k = 0; k < n; ++k) {
            gx += c->N[k * n + i] * fx[k];
            gy += c->N[k * n + i] * fy[k];
        }
        const double t = -(sn[i] * gx - cs[i] * gy + tq[i]);
        tau[i] = t;
        r += t;
    }
    *fx_sum = sx;
    *fy_sum = sy;
    *rot = r;
    *dissipated = d;
}

/* b (R, 3) and A (R, 3, 3) of (w_x'', w_y'', theta_0'') = b + A xi at theta_0 = 0. */
int kinematic_affine(long R, long n, const double *phi, const double *phi_dot,
                     const double *phi_ddot, const double *T, const double *N, const double *H,
                     const double *P, const double *k, double *b, double *A)
{
    if (n < 2 || n > NMAX) return 1;
    const Chain c = chain(n, T, N, H, P, k);
    for (long row = 0; row < R; ++row) {
        double th[NMAX], sd[NMAX], acc[NMAX], sn[NMAX], cs[NMAX], one[NMAX];
        shape_angles(&c, phi + row * (n - 1), th);
        shape_angles(&c, phi_dot + row * (n - 1), sd);
        shape_angles(&c, phi_ddot + row * (n - 1), acc);
        for (long i = 0; i < n; ++i) {
            sn[i] = sin(th[i]);
            cs[i] = cos(th[i]);
            one[i] = 1.0;
        }
        double total = 0.0, known = 0.0, cor = 0.0, cor_r = 0.0;
        for (long j = 0; j < n; ++j) {
            double cj = 0.0;  /* sum_i H_ij sin(theta_i - theta_j) */
            for (long i = 0; i < n; ++i) {
                const double cosd = cs[i] * cs[j] + sn[i] * sn[j];
                const double inertia = (i == j ? c.I : 0.0) + H[i * n + j] * cosd;
                total += inertia;
                known += inertia * acc[j];
                cj += H[i * n + j] * (sn[i] * cs[j] - cs[i] * sn[j]);
            }
            cor += cj * sd[j] * sd[j];
            cor_r += 2.0 * cj * sd[j];
        }
        double fx[4], fy[4], rot[4], d;
        friction(&c, sn, cs, sd, 0.0, 0.0, &fx[0], &fy[0], NULL, &rot[0], &d);
        friction(&c, sn, cs, NULL, 1.0, 0.0, &fx[1], &fy[1], NULL, &rot[1], &d);
        friction(&c, sn, cs, NULL, 0.0, 1.0, &fx[2], &fy[2], NULL, &rot[2], &d);
        friction(&c, sn, cs, one, 0.0, 0.0, &fx[3], &fy[3], NULL, &rot[3], &d);
        double *bo = b + row * 3, *Ao = A + row * 9;
        bo[0] = fx[0] / c.mass;
        bo[1] = fy[0] / c.mass;
        bo[2] = -(known + cor + rot[0]) / total;
        for (int j = 0; j < 3; ++j) {
            Ao[0 * 3 + j] = fx[j + 1] / c.mass;
            Ao[1 * 3 + j] = fy[j + 1] / c.mass;
            Ao[2 * 3 + j] = -(rot[j + 1] + (j == 2 ? cor_r : 0.0)) / total;
        }
    }
    return 0;
}

/* The rows of kinematic_rhs on the viscous law (law NULL) or law C_reg (law as for
 * coulomb_friction). */
static void rhs_rows(const Chain *cp, const double *law, long R, const double *z,
                     const double *phi, const double *phi_dot, const double *phi_ddot,
                     double *z_dot, double *power, double *dissipated, double *torque)
{
    const Chain c = *cp;
    const long n = c.n;
    const double *H = c.H, *P = c.P;
    for (long row = 0; row < R; ++row) {
        const double *zr = z + row * 6;
        double th[NMAX], td[NMAX], acc[NMAX], sn[NMAX], cs[NMAX], known[NMAX], res[NMAX];
        double inertia[NMAX * NMAX];
        shape_angles(&c, phi + row * (n - 1), th);
        shape_angles(&c, phi_dot + row * (n - 1), td);
        shape_angles(&c, phi_ddot + row * (n - 1), acc);
        for (long i = 0; i < n; ++i) {
            th[i] += zr[0];
            td[i] += zr[3];
            sn[i] = sin(th[i]);
            cs[i] = cos(th[i]);
        }
        double total = 0.0, rhs_sum = 0.0;
        for (long i = 0; i < n; ++i) {
            double cor = 0.0, kn = 0.0;
            for (long j = 0; j < n; ++j) {
                const double cosd = cs[i] * cs[j] + sn[i] * sn[j];
                const double sind = sn[i] * cs[j] - cs[i] * sn[j];
                const double m = (i == j ? c.I : 0.0) + H[i * n + j] * cosd;
                inertia[i * n + j] = m;
                total += m;
                kn += m * acc[j];
                cor += H[i * n + j] * sind * td[j] * td[j];
            }
            known[i] = kn;
            res[i] = cor;  /* the bias, completed below */
        }
        /* Friction at the actual link velocities, and its generalised force per link. */
        double tau[NMAX], sx, sy, rot, d;
        if (law)
            coulomb_friction(&c, law, sn, cs, td, zr[4], zr[5], &sx, &sy, tau, &rot, &d);
        else
            friction(&c, sn, cs, td, zr[4], zr[5], &sx, &sy, tau, &rot, &d);
        for (long i = 0; i < n; ++i) {
            res[i] += tau[i];  /* bias_i */
            rhs_sum += known[i] + res[i];
        }
        const double th0_ddot = -rhs_sum / total;
        double resid[NMAX];
        for (long i = 0; i < n; ++i) {
            double v = res[i];
            for (long j = 0; j < n; ++j) v += inertia[i * n + j] * (th0_ddot + acc[j]);
            resid[i] = v;
        }
        double pw = 0.0;
        const double *pd = phi_dot + row * (n - 1);
        double *u = torque + row * (n - 1);
        for (long j = 0; j < n - 1; ++j) {
            double v = 0.0;
            for (long i = 0; i < n; ++i) v += P[j * n + i] * resid[i];
            u[j] = -v;
            pw += u[j] * pd[j];
        }
        double *zd = z_dot + row * 6;
        zd[0] = zr[3];
        zd[1] = zr[4];
        zd[2] = zr[5];
        zd[3] = th0_ddot;
        zd[4] = sx / c.mass;
        zd[5] = sy / c.mass;
        power[row] = pw;
        dissipated[row] = d;
    }
}

/* kinematic_rhs: z (R, 6) -> z' (R, 6), input power (R), dissipation (R), torques (R, n-1). */
int kinematic_rhs(long R, long n, const double *z, const double *phi, const double *phi_dot,
                  const double *phi_ddot, const double *T, const double *N, const double *H,
                  const double *P, const double *k, double *z_dot, double *power,
                  double *dissipated, double *torque)
{
    if (n < 2 || n > NMAX) return 1;
    const Chain c = chain(n, T, N, H, P, k);
    rhs_rows(&c, NULL, R, z, phi, phi_dot, phi_ddot, z_dot, power, dissipated, torque);
    return 0;
}

/* coulomb_kinematic_rhs: kinematic_rhs on law C_reg, law = {mu_t, mu_n, mu_r, normal force,
 * mu_max v_reg} (k's c_t, c_n and c_rot are not read). */
int coulomb_kinematic_rhs(long R, long n, const double *z, const double *phi,
                          const double *phi_dot, const double *phi_ddot, const double *T,
                          const double *N, const double *H, const double *P, const double *k,
                          const double *law, double *z_dot, double *power, double *dissipated,
                          double *torque)
{
    if (n < 2 || n > NMAX) return 1;
    const Chain c = chain(n, T, N, H, P, k);
    rhs_rows(&c, law, R, z, phi, phi_dot, phi_ddot, z_dot, power, dissipated, torque);
    return 0;
}
