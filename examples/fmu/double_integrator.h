/* The model's state and its step, shared by the FMI 2.0 and 3.0 sources. */
#include <stdlib.h>
#include <string.h>
#include <stdio.h>
#define NV 10   /* x0 y0 vx0 vy0 ax ay x y vx vy  == value references 0..9 */
enum { X0, Y0, VX0, VY0, AX, AY, X, Y, VX, VY };
#ifndef FAIL_AFTER
#define FAIL_AFTER -1
#endif

static inline void euler(double *r, double h) {
    double vx = r[VX], vy = r[VY];
    r[X]  = r[X] + h * vx;
    r[Y]  = r[Y] + h * vy;
    r[VX] = vx + h * r[AX];
    r[VY] = vy + h * r[AY];
}
