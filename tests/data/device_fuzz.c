/* tests/test_device.py's fuzz driver: the device under AddressSanitizer and UBSan, fed frames with
 * good CRCs of every type (random bodies, biased to the fields' interesting values), raw junk,
 * wrong versions, missed deadlines and samples; every 2000 frames a random valid controller set
 * (1..8 states, any flags, coefficients up to 1e6) is loaded and armed, and the armed samples
 * see random counts. Prints what it counted; any memory or undefined-behaviour error aborts. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "rip_device.h"
static uint32_t s = 12345u;
static uint32_t rnd(void) { s ^= s << 13; s ^= s >> 17; s ^= s << 5; return s; }
static const uint8_t types[] = {0x01, 0x02, 0x03, 0x04, 0x05, 0x10, 0x11, 0x12, 0x20, 0x81, 0x99};
static void put_f(uint8_t *p, float v) { memcpy(p, &v, 4); } /* little-endian host */
static uint32_t random_set(uint8_t *set)
{
    uint32_t nc = 1 + rnd() % 8, flags = rnd() % 4, n = RIP_SET_LENGTH(nc, flags), i, pos = 28;
    uint32_t floats = nc * nc + 11 * nc + 10;
    memset(set, 0, n);
    set[0] = 0xe8; set[1] = 0x03; set[5] = 0x10; set[9] = 0x10;
    put_f(set + 12, 10.0f); put_f(set + 16, 0.1f); put_f(set + 20, 0.4f);
    set[24] = (uint8_t)nc; set[25] = (uint8_t)flags;
    for (i = 0; i < floats; i++, pos += 4) put_f(set + pos, (float)((int32_t)(rnd() % 2001) - 1000) / (rnd() % 2 ? 500.0f : 1e-3f));
    for (i = 0; i < nc; i++) set[pos++] = (uint8_t)(rnd() % 2);
    if (flags & 2) for (i = 0; i < nc; i++) set[pos++] = (uint8_t)(int8_t)((int32_t)(rnd() % (nc + 1)) - 1);
    if (flags & 1) for (i = 0; i < 11; i++, pos += 4) put_f(set + pos, i == 9 ? 5.0f : (float)(rnd() % 100) / 10.0f);
    return n;
}
int main(int argc, char **argv)
{
    static rip_device_t d;
    rip_device_config_t cfg = {1000, 4096, 4096, 10.0f, 1.5f, 100, 64, 8, 1, 0, 0};
    uint8_t body[244], wire[RIP_LINK_MAX_WIRE], out[512];
    long k, n = argc > 1 ? atol(argv[1]) : 200000, armed = 0;
    uint32_t now = 0, i, len;
    rip_device_init(&d, &cfg);
    for (k = 0; k < n; k++) {
        if (k % 2000 == 0) {
            static uint8_t set[RIP_SET_MAX];
            uint32_t sn = random_set(set), j;
            int r = rip_device_load(&d, set, sn);
            if (r) { printf("refused %d\n", r); return 1; }
            int32_t a0 = (int32_t)(rnd() % 3 ? 10 : 2048);
            for (j = 0; j < 16; j++) { now += 1000; (void)rip_device_step(&d, 0, a0, now); }
            body[0] = (uint8_t)(rnd() % 2);
            len = rip_frame_encode(1, 0x04, (uint16_t)rnd(), now, body, 0, wire); /* DISARM */
            rip_device_rx(&d, wire, len, now);
            len = rip_frame_encode(1, 0x03, (uint16_t)rnd(), now, body, 1, wire); /* ARM */
            rip_device_rx(&d, wire, len, now);
            armed += d.armed != 0;
        }
        uint8_t t = types[rnd() % sizeof types];
        len = rnd() % 8 == 0 ? rnd() % 245 : (rnd() % 6) * 4 + (rnd() % 3);
        if (d.armed && rnd() % 4) { now += 1000; (void)rip_device_step(&d, (int32_t)(rnd() % 200) - 100, (int32_t)(rnd() % 8192) - 4096, now); }
        for (i = 0; i < len; i++) body[i] = (uint8_t)(rnd() % 4 == 0 ? rnd() : rnd() % 3);
        if (t == 0x10 && len == 4 && rnd() % 2) { body[0] = (uint8_t)rnd(); body[1] = (uint8_t)(rnd() % 3); }
        if (t == 0x11 && len >= 2) { body[0] = (uint8_t)rnd(); body[1] = (uint8_t)(rnd() % 4); }
        if (t == 0x20 && len >= 4) { memset(body, 0, 4); body[0] = (uint8_t)(rnd() % 70); }
        if (rnd() % 50 == 0) {
            for (i = 0; i < 300; i++) wire[i % sizeof wire] = (uint8_t)rnd();
            rip_device_rx(&d, wire, sizeof wire, now);
        } else {
            uint32_t w = rip_frame_encode((uint8_t)(rnd() % 40 ? 1 : 2), t, (uint16_t)rnd(), now, body, len, wire);
            rip_device_rx(&d, wire, w, now);
        }
        if (rnd() % 3 == 0) {
            now += 1000;
            if (rnd() % 500 == 0) rip_device_missed_deadline(&d);
            (void)rip_device_step(&d, (int32_t)(rnd() % 7) - 3 + (rnd() % 200 == 0 ? 5000 : 0), (int32_t)(rnd() % 5), now);
        }
        while (rip_device_tx(&d, out, rnd() % 2 ? sizeof out : 7)) {}
    }
    printf("armed %ld times; ", armed);
    printf("frames %lu bad %lu crc %lu naks %lu loaded %d mode %d\n", (unsigned long)d.count.frames,
           (unsigned long)d.count.bad_frames, (unsigned long)d.count.crc_errors, (unsigned long)d.count.naks,
           d.loaded, rip_device_mode(&d));
    return 0;
}
