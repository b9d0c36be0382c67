/* A simulated 4-wire resistive touch film and the ATmega2560's ADC, for the host build, the
 * unit tests and the simavr harness (double precision; never part of the firmware).
 *
 * Two resistive layers, X (R_x between the X- and X+ electrodes) and Y (R_y between Y- and
 * Y+); where the ball presses, the layers touch through R_touch. The contact point is (u, v):
 * the fractions of the way from X- to X+ and from Y- to Y+. Each pin is driven high (the
 * supply), driven low (ground) or left floating (an ADC input draws no current). The node
 * voltages follow from Kirchhoff's current law at the two contact points (a 2 x 2 system). A
 * pin whose layer is connected to nothing driven floats: the ADC then reads what its
 * sample-and-hold capacitor kept from the previous conversion.
 *
 * The ADC: code = floor(1024 V / V_ref + noise), clamped to 0 .. 1023, with Gaussian noise
 * of `noise_lsb` codes from a seeded generator (deterministic).
 */
#ifndef SIM_FILM_H
#define SIM_FILM_H

#include <stdint.h>

typedef struct {
    double rx_ohm, ry_ohm;  /* layer resistances, electrode to electrode [ohm] */
    double r_touch_ohm;     /* contact resistance under the ball [ohm] */
    double vcc;             /* supply and ADC reference [V] */
    double noise_lsb;       /* ADC noise, standard deviation [codes] */
    double u, v;            /* contact point, fractions X- -> X+ and Y- -> Y+ */
    int contact;            /* the ball presses the layers together */
    uint64_t rng;           /* noise generator state */
    double held_v;          /* the ADC's sample-and-hold voltage */
    uint32_t violations;    /* drive patterns that short a pin or drive the sensed pin */
    uint32_t floating_reads;
} sim_film_t;

/* Pin bits as in core/film.h. */
void sim_film_init(sim_film_t *f, uint64_t seed);
/* Voltage at `pin` with pins `high` / `low` driven [V]; *defined = 0 if it floats. */
double sim_film_voltage(const sim_film_t *f, uint8_t high, uint8_t low, uint8_t pin, int *defined);
/* One ADC conversion of `pin` (counts violations and floating reads). */
uint16_t sim_film_adc(sim_film_t *f, uint8_t high, uint8_t low, uint8_t pin);

#endif
