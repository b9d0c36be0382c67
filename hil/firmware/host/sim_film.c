#include "sim_film.h"

#include <math.h>

#define XP 0x01u
#define XM 0x02u
#define YP 0x04u
#define YM 0x08u

void sim_film_init(sim_film_t *f, uint64_t seed)
{
    f->rx_ohm = 500.0;
    f->ry_ohm = 700.0;
    f->r_touch_ohm = 300.0;
    f->vcc = 5.0;
    f->noise_lsb = 0.5;
    f->u = f->v = 0.5;
    f->contact = 1;
    f->rng = seed * 2654435761u + 0x9E3779B97F4A7C15ull;
    if (!f->rng) f->rng = 1;
    f->held_v = 0.0;
    f->violations = 0;
    f->floating_reads = 0;
}

static double clamp01(double a) { return a < 1e-4 ? 1e-4 : (a > 1.0 - 1e-4 ? 1.0 - 1e-4 : a); }

double sim_film_voltage(const sim_film_t *f, uint8_t high, uint8_t low, uint8_t pin, int *defined)
{
    double u = clamp01(f->u), v = clamp01(f->v);
    /* conductances from each electrode to its layer's contact node */
    double g[4] = {1.0 / (f->rx_ohm * (1.0 - u)), 1.0 / (f->rx_ohm * u),
                   1.0 / (f->ry_ohm * (1.0 - v)), 1.0 / (f->ry_ohm * v)};
    const uint8_t bit[4] = {XP, XM, YP, YM};
    double gx = 0, ix = 0, gy = 0, iy = 0; /* driven conductance and injected current */
    for (int k = 0; k < 4; k++) {
        if (!((high | low) & bit[k])) continue;
        double vk = (high & bit[k]) ? f->vcc : 0.0;
        if (k < 2) {
            gx += g[k];
            ix += g[k] * vk;
        } else {
            gy += g[k];
            iy += g[k] * vk;
        }
    }
    double gt = f->contact ? 1.0 / f->r_touch_ohm : 0.0;
    /* [gx + gt, -gt; -gt, gy + gt] [vx; vy] = [ix; iy] */
    double a = gx + gt, b = -gt, c = -gt, d = gy + gt;
    double det = a * d - b * c;
    int x_defined = gx > 0 || (gt > 0 && gy > 0);
    int y_defined = gy > 0 || (gt > 0 && gx > 0);
    double vx = 0, vy = 0;
    if (det != 0.0) {
        vx = (ix * d - b * iy) / det;
        vy = (a * iy - c * ix) / det;
    } else if (gx > 0) {
        vx = ix / gx;
    } else if (gy > 0) {
        vy = iy / gy;
    }
    int on_x = (pin & (XP | XM)) != 0;
    if (pin & (high | low)) { /* a driven pin reads its own drive */
        *defined = 1;
        return (pin & high) ? f->vcc : 0.0;
    }
    *defined = on_x ? x_defined : y_defined;
    return on_x ? vx : vy;
}

static double gauss(uint64_t *s)
{
    double r[2];
    for (int i = 0; i < 2; i++) { /* xorshift64* */
        uint64_t x = *s;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        *s = x;
        r[i] = ((double)((x * 2685821657736338717ull) >> 11) + 0.5) / 9007199254740992.0;
    }
    return sqrt(-2.0 * log(r[0])) * cos(6.283185307179586 * r[1]);
}

uint16_t sim_film_adc(sim_film_t *f, uint8_t high, uint8_t low, uint8_t pin)
{
    if ((high & low) || (pin & (high | low))) f->violations++;
    int defined;
    double volts = sim_film_voltage(f, high, low, pin, &defined);
    if (!defined) {
        f->floating_reads++;
        volts = f->held_v;
    }
    f->held_v = volts;
    double code = floor(1024.0 * volts / f->vcc + f->noise_lsb * gauss(&f->rng));
    if (code < 0) code = 0;
    if (code > 1023) code = 1023;
    return (uint16_t)code;
}
