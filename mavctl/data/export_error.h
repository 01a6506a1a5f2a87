/* mavctl exported laws: the error the Python laws feed their solvers (Controller._augmented_error).
 * Included once by the law's .c file; needs mavctl_controller.h and the law's data header
 * (LAW_IX, LAW_IY, LAW_IPSI, LAW_INTEGRAL, LAW_PI, LAW_TWO_PI, LAW_FMOD, LAW_SIN, LAW_COS, LAW_FABS,
 * STATE_BOUND).
 */
#ifndef MAVCTL_EXPORT_ERROR_H
#define MAVCTL_EXPORT_ERROR_H
#include <math.h>

static mavctl_real law_wrap_angle(mavctl_real a)   /* to [-pi, pi), as numpy's (a + pi) % 2pi - pi */
{
    mavctl_real r = LAW_FMOD(a + LAW_PI, LAW_TWO_PI);
    if (r < 0) r += LAW_TWO_PI;
    return r - LAW_PI;
}

static int law_rejected(const mavctl_real v[MAVCTL_NX])   /* non-finite or beyond STATE_LIMIT x its scale */
{
    int i;
    for (i = 0; i < MAVCTL_NX; i++)
        if (!isfinite(v[i]) || LAW_FABS(v[i]) > STATE_BOUND[i]) return 1;
    return 0;
}

/* e = x - ref, the heading error wrapped, (x, y) turned into the heading frame Rz(-psi_b), then xi */
static void law_error(const mavctl_real x[MAVCTL_NX], const mavctl_real *ref, const mavctl_real xi[3],
                      mavctl_real *e)
{
    int i;
    mavctl_real cp, sp, ex, ey;
    for (i = 0; i < MAVCTL_NX; i++) e[i] = x[i] - (ref ? ref[i] : 0);
    e[LAW_IPSI] = law_wrap_angle(e[LAW_IPSI]);
    cp = LAW_COS(x[LAW_IPSI]);
    sp = LAW_SIN(x[LAW_IPSI]);
    ex = e[LAW_IX];
    ey = e[LAW_IY];
    e[LAW_IX] = cp * ex + sp * ey;
    e[LAW_IY] = -sp * ex + cp * ey;
#if LAW_INTEGRAL
    for (i = 0; i < 3; i++) e[MAVCTL_NX + i] = xi[i];
#else
    (void)xi;
#endif
}
#endif
