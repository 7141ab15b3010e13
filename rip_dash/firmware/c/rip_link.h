/* rip_link.h: the rig link's frames (docs/protocol.md "Frames"), byte for byte as
 * rip_dash/link/protocol.py: COBS framing with a 0x00 delimiter, CRC-16/CCITT-FALSE
 * (poly 0x1021, init 0xFFFF, MSB first, no final xor), little-endian fields.
 * C99, no allocation, no library beyond <stdint.h>. */
#ifndef RIP_LINK_H
#define RIP_LINK_H

#include <stdint.h>

#define RIP_LINK_VERSION 1u
#define RIP_LINK_HEADER 8u   /* version u8, type u8, seq u16, t_us u32 */
#define RIP_LINK_MIN_FRAME 10u /* a header and a CRC [bytes, decoded] */
#define RIP_LINK_MAX_FRAME 254u /* one COBS block [bytes, decoded] */
#define RIP_LINK_MAX_BODY 244u
#define RIP_LINK_MAX_WIRE 256u /* COBS code byte + 254 + the delimiter */

#ifdef __cplusplus
extern "C" {
#endif

/* CRC-16/CCITT-FALSE of n bytes, continuing crc (0xFFFF to start). */
uint16_t rip_crc16(const uint8_t *data, uint32_t n, uint16_t crc);
/* COBS of n bytes into out (room for n + n / 254 + 1 bytes); returns the bytes written. */
uint32_t rip_cobs_encode(const uint8_t *in, uint32_t n, uint8_t *out);
/* Inverse of rip_cobs_encode into out (cap bytes); -1 for bytes no encoder makes or no room. */
int32_t rip_cobs_decode(const uint8_t *in, uint32_t n, uint8_t *out, uint32_t cap);
/* A whole frame on the wire (COBS + 0x00) into out (n + 12 bytes, at most RIP_LINK_MAX_WIRE);
 * returns its length, n + 12, or 0 if the body is longer than RIP_LINK_MAX_BODY. */
uint32_t rip_frame_encode(uint8_t version, uint8_t type, uint16_t seq, uint32_t t_us,
                          const uint8_t *body, uint32_t n, uint8_t *out);

/* A decoded frame; body points into the decoder and is valid until its next byte. */
typedef struct {
    uint8_t version;
    uint8_t type;
    uint16_t seq;
    uint32_t t_us;
    const uint8_t *body;
    uint32_t n; /* body bytes */
} rip_frame_t;

/* Frames from a byte stream, one byte at a time; counts what it drops. Each byte is un-COBSed
 * and taken into the CRC as it arrives, so the delimiter costs a compare, not a pass over the
 * frame (an ATmega328P decodes a 200-byte part beside a 1 ms step, with 64 bytes of UART buffer). */
typedef struct {
    uint32_t frames;     /* frames with a good CRC (any version) */
    uint32_t bad_frames; /* not COBS, shorter than 10 or longer than 254 bytes */
    uint32_t crc_errors;
    uint16_t enc;        /* encoded bytes since the last delimiter */
    uint16_t len;        /* decoded bytes in buf */
    uint16_t crc;        /* CRC-16 of buf[0, len - 2): the bytes before the frame's own CRC */
    uint8_t left;        /* bytes left in the COBS block; 0: the next byte is a code */
    uint8_t zero;        /* the block ended by a zero (its code < 255): owed before the next */
    uint8_t overflow;
    uint8_t buf[RIP_LINK_MAX_WIRE - 1]; /* the frame decoded so far */
} rip_decoder_t;

void rip_decoder_init(rip_decoder_t *dec);
/* Take one byte; 1 when it completes a frame with a good CRC (then *f is set), else 0. */
int rip_decoder_byte(rip_decoder_t *dec, uint8_t byte, rip_frame_t *f);
uint32_t rip_decoder_size(void); /* sizeof(rip_decoder_t), for hosts binding the library */

/* Little-endian fields. */
void rip_put_u16(uint8_t *p, uint16_t v);
void rip_put_u32(uint8_t *p, uint32_t v);
void rip_put_f32(uint8_t *p, float v);
uint16_t rip_get_u16(const uint8_t *p);
uint32_t rip_get_u32(const uint8_t *p);
float rip_get_f32(const uint8_t *p);

#ifdef __cplusplus
}
#endif
#endif /* RIP_LINK_H */
