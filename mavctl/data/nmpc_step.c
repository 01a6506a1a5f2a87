/* mavctl nonlinear MPC, one sample per mavctl_step: the law of mavctl.controllers.nmpc in C.
 *
 * Per sample, exactly as NMPCController.step: the error e (heading-frame turn, wrap, integrators);
 * the OCP's parameter p = (x, xi, previous input, reference with the nearest heading) / Bryson
 * scales; the start: the shifted previous solution (primal and duals), or after a reset or a
 * fallback the LQR rollout (cold_start) with zero duals; CasADi's generated sqpmethod + qrqp
 * (mavctl_nmpc_casadi.c: the iteration budget and options of the design, e.g. one SQP
 * iteration = real-time iteration); the solution is used when the solver returns 0 (sqpmethod
 * stopped at its budget or converged), it is finite and its first input within the limits
 * (to 1e-6 of the range); otherwise the LQR law -K e (return 1).  The input is clipped to the
 * limits and the rate limit from the previous input; the integrators advance unless an input
 * is outside its range.  Data in mavctl_nmpc_data.h; no dynamic allocation.
 */
#include <math.h>
#include <stddef.h>

#include "mavctl_controller.h"
#include "mavctl_spec_hash.h"
#include "mavctl_nmpc_data.h"
#include "export_error.h"
#include "mavctl_nmpc_casadi.h"

/* CasADi's real type must be mavctl's (both follow --precision) */
typedef char mavctl_same_real[(sizeof(casadi_real) == sizeof(mavctl_real)) ? 1 : -1];

static casadi_int iw[NMPC_SZ_IW];
static casadi_real work[NMPC_SZ_W];
static const casadi_real *args[NMPC_SZ_ARG];
static casadi_real *results[NMPC_SZ_RES];
static mavctl_real xi[3], u_prev[MAVCTL_NU], e[NMPC_NE], p[NMPC_NP];
static mavctl_real w0[NMPC_NW], lam_x0[NMPC_NW], lam_g0[NMPC_NG];
static mavctl_real w_out[NMPC_NW], lam_x_out[NMPC_NW], lam_g_out[NMPC_NG], g_out[NMPC_NG], f_out[1], lam_p_out[NMPC_NP];
static int have_warm, solver_mem = -1, last_code;

static void parameters(const mavctl_real state[MAVCTL_NX], const mavctl_real *reference)
{
    int i;
    for (i = 0; i < MAVCTL_NX; i++) p[i] = state[i] / X_SCALE[i];
#if LAW_INTEGRAL
    for (i = 0; i < 3; i++) p[MAVCTL_NX + i] = xi[i] / X_SCALE[MAVCTL_NX + i];
#endif
#if NMPC_RATE_LIMITS
    for (i = 0; i < MAVCTL_NU; i++) p[NMPC_NQ + i] = u_prev[i] / X_SCALE[NMPC_NQ + i];
#endif
    for (i = 0; i < MAVCTL_NX; i++) {
        mavctl_real r = reference ? reference[i] : 0;
        if (i == LAW_IPSI) r = state[LAW_IPSI] - e[LAW_IPSI];   /* the reference heading nearest the current one */
        p[NMPC_NXA + i] = r / X_SCALE[i];
    }
}

static void cold_start(void)
{
    int i;
    args[0] = p;
    results[0] = w0;
    mavctl_nmpc_cold_start(args, results, iw, work, 0);
    for (i = 0; i < NMPC_NW; i++) lam_x0[i] = 0;
    for (i = 0; i < NMPC_NG; i++) lam_g0[i] = 0;
}

static int solve(void)   /* the solver's return code: 0 when its iterate may be used */
{
    args[0] = w0; args[1] = p; args[2] = LBX; args[3] = UBX; args[4] = LBG; args[5] = UBG;
    args[6] = lam_x0; args[7] = lam_g0;
    results[0] = w_out; results[1] = f_out; results[2] = g_out; results[3] = lam_x_out; results[4] = lam_g_out;
    results[5] = lam_p_out;
    return mavctl_nmpc_solver(args, results, iw, work, solver_mem);
}

static void shift(void)
{
    args[0] = w_out; args[1] = lam_x_out; args[2] = lam_g_out; args[3] = p;
    results[0] = w0; results[1] = lam_x0; results[2] = lam_g0;
    mavctl_nmpc_shift(args, results, iw, work, 0);
}

void mavctl_reset(void)
{
    int i;
    for (i = 0; i < 3; i++) xi[i] = 0;
    for (i = 0; i < MAVCTL_NU; i++) u_prev[i] = 0;
    have_warm = 0;
    last_code = 0;
}

int mavctl_init(void)
{
    if (solver_mem < 0) solver_mem = mavctl_nmpc_solver_checkout();   /* once: CasADi's memory slots are few */
    mavctl_reset();
    return solver_mem < 0;
}

int mavctl_step(const mavctl_real state[MAVCTL_NX], const mavctl_real reference[MAVCTL_NX],
                mavctl_real inputs[MAVCTL_NU])
{
    mavctl_real u[MAVCTL_NU], sum = 0;
    int i, j, ok, outside = 0;
    if (law_rejected(state) || (reference && law_rejected(reference))) return -1;
    law_error(state, reference, xi, e);
    parameters(state, reference);
    if (!(NMPC_WARM_START && have_warm)) cold_start();
    last_code = solve();
    ok = last_code == 0;
    for (i = 0; i < NMPC_NW; i++) sum += w_out[i];
    ok = ok && isfinite(sum);
    for (j = 0; j < MAVCTL_NU; j++) {
        u[j] = w_out[NMPC_U0 + j] * U_SCALE[j];
        ok = ok && u[j] >= LOWER[j] - BOUND_SLACK[j] && u[j] <= UPPER[j] + BOUND_SLACK[j];
    }
    if (!ok) {
        for (j = 0; j < MAVCTL_NU; j++) {
            mavctl_real s = 0;
            for (i = 0; i < NMPC_NE; i++) s += -K_GAIN[j * NMPC_NE + i] * e[i];
            u[j] = s;
        }
    }
    for (j = 0; j < MAVCTL_NU; j++) {   /* numpy's clip: minimum(maximum(u, lo), hi) */
        u[j] = u[j] > LOWER[j] ? u[j] : LOWER[j];
        u[j] = u[j] < UPPER[j] ? u[j] : UPPER[j];
#if NMPC_RATE_LIMITS
        {
            mavctl_real lo = u_prev[j] - RATE_STEP[j], hi = u_prev[j] + RATE_STEP[j];
            u[j] = u[j] > lo ? u[j] : lo;
            u[j] = u[j] < hi ? u[j] : hi;
        }
#endif
        outside = outside || u[j] > UPPER[j] || u[j] < LOWER[j];
    }
    if (!ok) {
        have_warm = 0;
    } else if (NMPC_WARM_START) {
        shift();
        have_warm = 1;
    }
    for (j = 0; j < MAVCTL_NU; j++) {
        u_prev[j] = u[j];
        inputs[j] = u[j];
    }
#if LAW_INTEGRAL
    if (!outside)
        for (i = 0; i < 3; i++) xi[i] = xi[i] + NMPC_DT * e[INTEGRATED_INDEX[i]];
#else
    (void)outside;
#endif
    return !ok;
}

int mavctl_nmpc_last(void)   /* the solver's return code of the last sample */
{
    return last_code;
}

const char *mavctl_spec_hash(void)
{
    return MAVCTL_SPEC_HASH;
}
