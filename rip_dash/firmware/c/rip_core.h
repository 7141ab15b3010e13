/* rip_core.h: the controller of rip_dash's FirmwareSpec contract (rip_dash/firmware/spec.py),
 * table-driven: the compensator's matrices are loaded at run time into a rip_params_t from the
 * link's controller set (docs/protocol.md, "The controller set"), at most RIP_MAX_NC states.
 *
 * Every sum is taken in the order of rip_dash/firmware/reference.py (acc = 0; acc += a[j] x[j]
 * over the states, then the two measurements, then the commanded voltage), so the double build
 * (-DRIP_F64) gives the reference's bits and the float build (the default, for FPUs without
 * double) the generated float32 rip_controller.c's. A zero coefficient's product is skipped, as
 * the generated C leaves it out (adding 0 * x changes no finite sum but the sign of a zero).
 * Angles [rad], voltages [V].
 * C99, no allocation, no library beyond <math.h> and <stdint.h>. */
#ifndef RIP_CORE_H
#define RIP_CORE_H

#include <stdint.h>

#ifndef RIP_MAX_NC /* at most 8: the nonzero masks are bytes */
#ifdef __AVR__
#define RIP_MAX_NC 4 /* an ATmega328P's 2 KB of RAM */
#else
#define RIP_MAX_NC 8 /* most compensator states a rip_params_t holds */
#endif
#endif

#ifdef RIP_F64
typedef double rip_real;
#else
typedef float rip_real;
#endif

#define RIP_MODE_OFF 0
#define RIP_MODE_SWING 1
#define RIP_MODE_BALANCE 2
#define RIP_MODE_FAULT 3

/* Why the core's mode is FAULT. */
#define RIP_WHY_NONE 0
#define RIP_WHY_THETA 1     /* |theta| > theta_limit */
#define RIP_WHY_NONFINITE 2 /* the voltage was a NaN or an infinity */

/* rip_core_check's answers. */
#define RIP_SET_OK 0
#define RIP_SET_BAD 1     /* malformed: length, flags, a non-finite or out-of-range field */
#define RIP_SET_TOO_BIG 2 /* more than max_nc states */

#define RIP_SET_HEAD 28u
#define RIP_SET_SWING 0x01u /* flags: swing-up present */
#define RIP_SET_COPY 0x02u  /* flags: catch_copy present */
/* Bytes of a set with nc states and flags. */
#define RIP_SET_LENGTH(nc, flags)                                                              \
    (RIP_SET_HEAD + 4u * ((uint32_t)(nc) * (nc) + 11u * (nc) + 10u) + (uint32_t)(nc) +         \
     (((flags) & RIP_SET_COPY) ? (uint32_t)(nc) : 0u) + (((flags) & RIP_SET_SWING) ? 44u : 0u))
#define RIP_SET_MAX RIP_SET_LENGTH(RIP_MAX_NC, 3u)

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    uint32_t ts_us;                  /* sample period [us] */
    uint32_t counts_theta;           /* [counts/rev] */
    uint32_t counts_alpha;           /* [counts/rev] */
    rip_real theta_step, alpha_step; /* 2 pi / counts [rad] */
    rip_real vmax;                   /* saturation [V] */
    rip_real theta_limit;            /* arm-angle limit [rad] (the device's own) */
    rip_real catch_enter, catch_exit; /* [rad] */
    uint8_t nc, swing, copy;         /* states; swing-up present; catch_copy present */
    rip_real A[RIP_MAX_NC][RIP_MAX_NC], B[RIP_MAX_NC][2], C[RIP_MAX_NC], D[2], E[RIP_MAX_NC];
    rip_real Ce[4][RIP_MAX_NC], De[4][2], G[RIP_MAX_NC][2], W[RIP_MAX_NC];
    uint8_t reset[RIP_MAX_NC];
    int8_t catch_copy[RIP_MAX_NC];
    rip_real sw[11]; /* c, b, mr2, d, mu, Er, amax, kc, kd, a_m, b_m (SI units) */
    /* bit j of a row's mask: its coefficient j is not zero (the step skips zero products) */
    uint8_t A_nz[RIP_MAX_NC], B_nz[RIP_MAX_NC], C_nz, D_nz, Ce_nz[4], De_nz[4];
} rip_params_t;

typedef struct {
    rip_real x[RIP_MAX_NC]; /* compensator state x_c */
    int32_t turns;          /* whole turns added to wrap alpha at the last sample */
    uint8_t mode;           /* RIP_MODE_* */
    uint8_t started;        /* 0 until the first step after rip_core_init */
    uint8_t why;            /* RIP_WHY_* when FAULT */
} rip_core_t;

/* RIP_SET_OK, or why the set of n bytes cannot be loaded (max_nc: the holder's limit). */
int rip_core_check(const uint8_t *set, uint32_t n, uint32_t max_nc);
/* Load a checked set; theta_limit [rad] is the holder's own arm-angle limit. */
void rip_core_load(rip_params_t *p, const uint8_t *set, float theta_limit);
void rip_core_init(rip_core_t *s);
/* theta [rad], alpha wrapped to (-pi, pi] [rad] and alpha's whole turns, from counts. */
void rip_core_measure(const rip_params_t *p, int32_t theta_counts, int32_t alpha_counts,
                      rip_real *theta, rip_real *alpha, int32_t *turns);
/* One sample: the voltage to apply now [V], in this build's precision. */
rip_real rip_core_step(const rip_params_t *p, rip_core_t *s, int32_t theta_counts, int32_t alpha_counts);
int rip_core_mode(const rip_core_t *s);
/* For hosts binding the library: the structs' sizes, and 1 for the float build. */
uint32_t rip_core_params_size(void);
uint32_t rip_core_state_size(void);
int rip_core_is_f32(void);

#ifdef __cplusplus
}
#endif
#endif /* RIP_CORE_H */
