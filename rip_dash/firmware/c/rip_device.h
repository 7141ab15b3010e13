/* rip_device.h: the device of the rig link (docs/protocol.md, "Behaviour"): the controller core
 * (rip_core.h) behind the protocol (rip_link.h). A board (or rip-dash's emulator) calls
 *
 *   rip_device_init once;
 *   rip_device_rx with the bytes the host sent, as they arrive;
 *   rip_device_step once per sample period with the encoders' counts: it returns the voltage to
 *     drive [V] (clamped to the device's vmax; 0 V unless armed) and queues TELEMETRY;
 *   rip_device_missed_deadline when a sample came late (armed: the OVERRUN fault);
 *   rip_device_tx to drain the queued bytes into the UART.
 *
 * Safety lives here: the clamp, the arm-angle limit, the heartbeat watchdog, the arm rules and
 * the latched faults are the device's own, whatever the host sends.
 * C99, no allocation; the sizes below are compile-time (-D) for small RAMs. */
#ifndef RIP_DEVICE_H
#define RIP_DEVICE_H

#include <stdint.h>
#include "rip_core.h"
#include "rip_link.h"

#ifdef __AVR__ /* an ATmega328P's 2 KB of RAM: a rip_device_t of about 1.5 KB */
#ifndef RIP_OL_MAX
#define RIP_OL_MAX 32
#endif
#ifndef RIP_TXQ
#define RIP_TXQ 128
#endif
#endif
#ifndef RIP_OL_MAX
#define RIP_OL_MAX 4096 /* most open-loop samples the device buffers */
#endif
#ifndef RIP_TXQ
#define RIP_TXQ 2048 /* bytes of the transmit queue (a frame that does not fit is dropped) */
#endif
#define RIP_REST_N 16       /* samples of the at-rest test */
#define RIP_REST_COUNTS 2   /* at rest: neither encoder moved by more than this [counts] */

/* Message types and NAK reasons (docs/protocol.md, Messages). */
enum {
    RIP_MSG_HELLO = 0x01, RIP_MSG_HEARTBEAT = 0x02, RIP_MSG_ARM = 0x03, RIP_MSG_DISARM = 0x04,
    RIP_MSG_STOP = 0x05, RIP_MSG_CTRL_BEGIN = 0x10, RIP_MSG_CTRL_PART = 0x11,
    RIP_MSG_CTRL_COMMIT = 0x12, RIP_MSG_OL_DATA = 0x20, RIP_MSG_INFO = 0x81,
    RIP_MSG_TELEMETRY = 0x82, RIP_MSG_ACK = 0x83, RIP_MSG_NAK = 0x84
};
enum {
    RIP_NAK_VERSION = 1, RIP_NAK_TYPE, RIP_NAK_LENGTH, RIP_NAK_NO_CONTROLLER, RIP_NAK_NOT_AT_REST,
    RIP_NAK_FAULTED, RIP_NAK_SET_CRC, RIP_NAK_SET_TS, RIP_NAK_SET_COUNTS, RIP_NAK_SET_VMAX,
    RIP_NAK_SET_TOO_BIG, RIP_NAK_SET_BAD, RIP_NAK_OL_ORDER, RIP_NAK_OL_EMPTY, RIP_NAK_ARMED
};
#define RIP_DEV_OPEN_LOOP 4 /* the mode while playing the open-loop buffer */
#define RIP_FAULT_THETA_LIMIT 0x01u
#define RIP_FAULT_WATCHDOG 0x02u
#define RIP_FAULT_NONFINITE 0x04u
#define RIP_FAULT_OVERRUN 0x08u

#ifdef __cplusplus
extern "C" {
#endif

/* The device's own constants (INFO's fields). */
typedef struct {
    uint32_t ts_us;        /* sample period [us] */
    uint32_t counts_theta; /* arm encoder [counts/rev] */
    uint32_t counts_alpha; /* pendulum encoder [counts/rev], count 0 upright */
    float vmax;            /* the clamp [V] */
    float theta_limit;     /* arm-angle limit [rad] */
    uint16_t watchdog_ms;  /* armed with no valid frame this long: WATCHDOG fault [ms] */
    uint16_t ol_capacity;  /* open-loop buffer [samples], <= RIP_OL_MAX */
    uint8_t max_nc;        /* most compensator states accepted, <= RIP_MAX_NC */
    uint8_t fw_major, fw_minor;
    uint8_t reserved;
} rip_device_config_t;

/* What the device counted (rip_device_counters). */
typedef struct {
    uint32_t frames;         /* valid frames from the host, acted on */
    uint32_t bad_frames;     /* not COBS, too short or too long */
    uint32_t crc_errors;
    uint32_t version_errors;
    uint32_t type_errors;
    uint32_t length_errors;
    uint32_t lost;           /* gaps in the host's seq */
    uint32_t overruns;       /* missed sample deadlines */
    uint32_t tx_dropped;     /* frames the transmit queue had no room for */
    uint32_t naks;
} rip_device_counters_t;

typedef struct {
    rip_device_config_t cfg;
    rip_decoder_t dec;
    rip_params_t params;
    rip_core_t core;
    rip_device_counters_t count;
    uint8_t loaded;   /* a controller is loaded */
    uint8_t armed;    /* 0, 1 the controller, 2 open loop */
    uint8_t faults;   /* latched RIP_FAULT_* */
    uint8_t hello;    /* a HELLO came: telemetry flows */
    uint8_t have_seq; /* a host seq was seen */
    uint8_t set_begun, set_pending;
    uint16_t tx_seq, ack_seq, last_seq;
    uint32_t last_rx_us; /* the device clock at the last valid frame [us] */
    float volts;         /* applied from the last sample on [V] */
    /* the controller set being received; set_crc_run: the CRC of set[0, set_filled), kept up as
     * the parts arrive so that CTRL_COMMIT has no CRC to take (a board's sample period) */
    uint16_t set_total, set_crc, set_filled, set_crc_run, commit_seq;
    uint8_t set[RIP_SET_MAX];
    /* the open-loop buffer, a ring */
    float ol[RIP_OL_MAX];
    uint16_t ol_head, ol_left;
    uint32_t ol_next; /* the index the next OL_DATA must start at */
    /* the last RIP_REST_N samples' counts, a ring */
    int32_t rest[RIP_REST_N][2];
    uint8_t rest_n, rest_i;
    /* the transmit queue: whole frames from txq[0] */
    uint16_t tx_len;
    uint8_t txq[RIP_TXQ];
} rip_device_t;

void rip_device_init(rip_device_t *d, const rip_device_config_t *cfg);
void rip_device_rx(rip_device_t *d, const uint8_t *bytes, uint32_t n, uint32_t now_us);
float rip_device_step(rip_device_t *d, int32_t theta_counts, int32_t alpha_counts, uint32_t now_us);
void rip_device_missed_deadline(rip_device_t *d); /* counts an overrun; armed: OVERRUN fault */
/* Load a controller set at once (a board's boot controller, before sampling starts): 0, or the
 * RIP_NAK_* reason it is refused for, as CTRL_COMMIT would. set may be d->set itself. */
int rip_device_load(rip_device_t *d, const uint8_t *set, uint32_t n);
uint32_t rip_device_tx(rip_device_t *d, uint8_t *out, uint32_t cap); /* drain queued bytes */
int rip_device_mode(const rip_device_t *d);
int rip_device_faults(const rip_device_t *d);
/* For hosts binding the library: the sizes of the structs, and the counters. */
uint32_t rip_device_size(void);
uint32_t rip_device_config_size(void);
void rip_device_counters(const rip_device_t *d, rip_device_counters_t *out);
uint32_t rip_device_ol_left(const rip_device_t *d);
int rip_device_loaded(const rip_device_t *d);

#ifdef __cplusplus
}
#endif
#endif /* RIP_DEVICE_H */
