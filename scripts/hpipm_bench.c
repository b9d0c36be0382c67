/* HPIPM on the MPC's QPs in their sparse (stage-wise) form: a benchmark only.
 *
 * scripts/bench_hpipm.py writes the problem file and builds this against an HPIPM and
 * BLASFEO install (headers and libhpipm.so, libblasfeo.so). Stages 0..N: the initial state
 * is eliminated (nx[0] = 0, x_1 = B u_0 + b_0 with b_0 = A x0 + E d), stage i < N has the
 * input box and, from stage 1 on, the state box (the ball states soft, one slack per
 * stage and state), stage N the state box. The cost is the MPC's, 1/2 [u; x]' diag(R2, Q2)
 * [u; x] + r' u + q' x per stage with the tick's targets in q and r.
 *
 * Input (doubles, little endian): N, nx, nu, ticks, warm (1: HPIPM's warm start from the
 * previous solution), then A (nx x nx), B (nx x nu) column-major, Q2, P2 (nx x nx), R2
 * (nu x nu), umax (nu), xmax (nx), soft (nx: 1 for a soft state bound), Z, z (the slack's
 * quadratic and linear weight), then per tick b (N nx), q (N nx: stages 1..N), r (N nu).
 * Output per tick: the rates (N nu), the IPM iterations, the status and the solve's time
 * [s] (CLOCK_MONOTONIC around d_ocp_qp_ipm_solve, the data updates included).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "hpipm_d_ocp_qp.h"
#include "hpipm_d_ocp_qp_dim.h"
#include "hpipm_d_ocp_qp_ipm.h"
#include "hpipm_d_ocp_qp_sol.h"

static double *read_doubles(FILE *f, size_t n) {
    double *v = malloc(n * sizeof(double));
    if (fread(v, sizeof(double), n, f) != n) {
        fprintf(stderr, "short input\n");
        exit(2);
    }
    return v;
}

static double now(void) {
    struct timespec t;
    clock_gettime(getenv("HPIPM_CPU_TIME") ? CLOCK_THREAD_CPUTIME_ID : CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: hpipm_bench IN OUT\n");
        return 2;
    }
    FILE *in = fopen(argv[1], "rb");
    double *head = read_doubles(in, 5);
    int N = (int)head[0], nx = (int)head[1], nu = (int)head[2], ticks = (int)head[3];
    int warm = (int)head[4];
    double *A = read_doubles(in, nx * nx), *B = read_doubles(in, nx * nu);
    double *Q2 = read_doubles(in, nx * nx), *P2 = read_doubles(in, nx * nx);
    double *R2 = read_doubles(in, nu * nu), *umax = read_doubles(in, nu);
    double *xmax = read_doubles(in, nx), *soft = read_doubles(in, nx);
    double *w = read_doubles(in, 2);
    int ns = 0;
    for (int i = 0; i < nx; ++i) ns += soft[i] != 0.0;

    int *vnx = calloc(N + 1, sizeof(int)), *vnu = calloc(N + 1, sizeof(int));
    int *vnbx = calloc(N + 1, sizeof(int)), *vnbu = calloc(N + 1, sizeof(int));
    int *vng = calloc(N + 1, sizeof(int)), *vnsbx = calloc(N + 1, sizeof(int));
    int *vnsbu = calloc(N + 1, sizeof(int)), *vnsg = calloc(N + 1, sizeof(int));
    for (int i = 0; i <= N; ++i) {
        vnx[i] = i == 0 ? 0 : nx;
        vnu[i] = i < N ? nu : 0;
        vnbx[i] = i == 0 ? 0 : nx;
        vnbu[i] = vnu[i];
        vnsbx[i] = i == 0 ? 0 : ns;
    }
    struct d_ocp_qp_dim dim;
    void *dim_mem = malloc(d_ocp_qp_dim_memsize(N));
    d_ocp_qp_dim_create(N, &dim, dim_mem);
    d_ocp_qp_dim_set_all(vnx, vnu, vnbx, vnbu, vng, vnsbx, vnsbu, vnsg, &dim);
    struct d_ocp_qp qp;
    void *qp_mem = malloc(d_ocp_qp_memsize(&dim));
    d_ocp_qp_create(&dim, &qp, qp_mem);

    int *idxbx = malloc(nx * sizeof(int)), *idxbu = malloc(nu * sizeof(int));
    int *idxs0 = malloc(nx * sizeof(int)), *idxsN = malloc(nx * sizeof(int));
    double *lbx = malloc(nx * sizeof(double)), *lbu = malloc(nu * sizeof(double));
    double *Zs = malloc(nx * sizeof(double)), *zs = malloc(nx * sizeof(double));
    double *zero = calloc(nx * nx + nx * nu + 1, sizeof(double));
    for (int i = 0; i < nx; ++i) {
        idxbx[i] = i;
        lbx[i] = -xmax[i];
    }
    for (int i = 0; i < nu; ++i) {
        idxbu[i] = i;
        lbu[i] = -umax[i];
    }
    for (int i = 0, k = 0; i < nx; ++i) {
        if (soft[i] != 0.0) {
            idxs0[k] = nu + i;           /* (soft index into [u box, x box] of a stage) */
            idxsN[k] = i;
            Zs[k] = w[0];
            zs[k] = w[1];
            ++k;
        }
    }
    for (int i = 0; i <= N; ++i) {
        if (i < N) {
            d_ocp_qp_set_B(i, B, &qp);
            if (i > 0) d_ocp_qp_set_A(i, A, &qp);
            d_ocp_qp_set_R(i, R2, &qp);
            d_ocp_qp_set_S(i, zero, &qp);
            d_ocp_qp_set_idxbu(i, idxbu, &qp);
            d_ocp_qp_set_lbu(i, lbu, &qp);
            d_ocp_qp_set_ubu(i, umax, &qp);
        }
        if (i > 0) {
            d_ocp_qp_set_Q(i, i == N ? P2 : Q2, &qp);
            d_ocp_qp_set_idxbx(i, idxbx, &qp);
            d_ocp_qp_set_lbx(i, lbx, &qp);
            d_ocp_qp_set_ubx(i, xmax, &qp);
            if (ns) {
                d_ocp_qp_set_idxs(i, i == N ? idxsN : idxs0, &qp);
                d_ocp_qp_set_Zl(i, Zs, &qp);
                d_ocp_qp_set_Zu(i, Zs, &qp);
                d_ocp_qp_set_zl(i, zs, &qp);
                d_ocp_qp_set_zu(i, zs, &qp);
            }
        }
    }
    struct d_ocp_qp_sol sol;
    void *sol_mem = malloc(d_ocp_qp_sol_memsize(&dim));
    d_ocp_qp_sol_create(&dim, &sol, sol_mem);
    struct d_ocp_qp_ipm_arg arg;
    void *arg_mem = malloc(d_ocp_qp_ipm_arg_memsize(&dim));
    d_ocp_qp_ipm_arg_create(&dim, &arg, arg_mem);
    d_ocp_qp_ipm_arg_set_default(SPEED, &arg);
    int iter_max = 50;
    double tol = 1e-8;
    d_ocp_qp_ipm_arg_set_iter_max(&iter_max, &arg);
    d_ocp_qp_ipm_arg_set_tol_stat(&tol, &arg);
    d_ocp_qp_ipm_arg_set_tol_eq(&tol, &arg);
    d_ocp_qp_ipm_arg_set_tol_ineq(&tol, &arg);
    d_ocp_qp_ipm_arg_set_tol_comp(&tol, &arg);
    d_ocp_qp_ipm_arg_set_warm_start(&warm, &arg);
    struct d_ocp_qp_ipm_ws ws;
    void *ws_mem = malloc(d_ocp_qp_ipm_ws_memsize(&dim, &arg));
    d_ocp_qp_ipm_ws_create(&dim, &arg, &ws, ws_mem);

    FILE *out = fopen(argv[2], "wb");
    double *b = malloc(N * nx * sizeof(double)), *q = malloc(N * nx * sizeof(double));
    double *r = malloc(N * nu * sizeof(double)), *u = malloc((N * nu + 3) * sizeof(double));
    for (int t = 0; t < ticks; ++t) {
        if (fread(b, sizeof(double), N * nx, in) != (size_t)(N * nx)
                || fread(q, sizeof(double), N * nx, in) != (size_t)(N * nx)
                || fread(r, sizeof(double), N * nu, in) != (size_t)(N * nu)) {
            fprintf(stderr, "short input at tick %d\n", t);
            return 2;
        }
        double t0 = now();
        for (int i = 0; i < N; ++i) {
            d_ocp_qp_set_b(i, b + i * nx, &qp);
            d_ocp_qp_set_q(i + 1, q + i * nx, &qp);
            d_ocp_qp_set_r(i, r + i * nu, &qp);
        }
        d_ocp_qp_ipm_solve(&qp, &sol, &arg, &ws);
        double elapsed = now() - t0;
        int status, iters;
        d_ocp_qp_ipm_get_status(&ws, &status);
        d_ocp_qp_ipm_get_iter(&ws, &iters);
        for (int i = 0; i < N; ++i) d_ocp_qp_sol_get_u(i, &sol, u + i * nu);
        u[N * nu] = iters;
        u[N * nu + 1] = status;
        u[N * nu + 2] = elapsed;
        fwrite(u, sizeof(double), N * nu + 3, out);
    }
    fclose(out);
    fclose(in);
    return 0;
}
