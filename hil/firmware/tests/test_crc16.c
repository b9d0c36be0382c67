/* CRC-16/CCITT-FALSE: the check value, the table against the bitwise definition, the
 * zero-remainder property and single-error detection. */
#include "helpers.h"

static uint16_t bitwise(const uint8_t *p, size_t n)
{
    uint16_t crc = 0xFFFF;
    for (size_t i = 0; i < n; i++) {
        crc ^= (uint16_t)(p[i] << 8);
        for (int k = 0; k < 8; k++)
            crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
    }
    return crc;
}

static void check_value(void **state)
{
    (void)state;
    assert_int_equal(crc16_ccitt_false((const uint8_t *)"123456789", 9), CRC16_CHECK);
    assert_int_equal(crc16_ccitt_false((const uint8_t *)"", 0), 0xFFFF);
}

static void table_matches_the_bitwise_definition(void **state)
{
    (void)state;
    assert_int_equal(crc16_table_entry(0), 0x0000);
    assert_int_equal(crc16_table_entry(1), 0x1021);
    assert_int_equal(crc16_table_entry(2), 0x2042);
    assert_int_equal(crc16_table_entry(3), 0x3063);
    assert_int_equal(crc16_table_entry(255), 0x1EF0);
    for (int i = 0; i < 256; i++) {
        uint16_t crc = (uint16_t)(i << 8);
        for (int k = 0; k < 8; k++)
            crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
        assert_int_equal(crc16_table_entry((uint8_t)i), crc);
    }
    uint8_t data[64];
    uint32_t x = 12345;
    for (int n = 0; n < 64; n++) {
        x = x * 1103515245u + 12345u;
        data[n] = (uint8_t)(x >> 16);
        assert_int_equal(crc16_ccitt_false(data, (size_t)n + 1), bitwise(data, (size_t)n + 1));
    }
}

static void whole_message_with_its_crc_is_zero_and_every_bit_error_is_caught(void **state)
{
    (void)state;
    uint8_t m[15] = {0x4D, 7, 0x40, 0xE2, 0x01, 0x00, 0xD2, 0x04, 0x78, 0xEC, 0x84, 0x03, 0x01};
    uint16_t crc = crc16_ccitt_false(m, 13);
    assert_int_equal(crc, 0xBEEB); /* hil/PROTOCOL.md's first example frame */
    m[13] = (uint8_t)(crc >> 8);
    m[14] = (uint8_t)crc;
    assert_int_equal(crc16_ccitt_false(m, 15), 0);
    for (int bit = 0; bit < 15 * 8; bit++) {
        m[bit / 8] ^= (uint8_t)(1u << (bit % 8));
        assert_int_not_equal(crc16_ccitt_false(m, 15), 0);
        m[bit / 8] ^= (uint8_t)(1u << (bit % 8));
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(check_value),
        cmocka_unit_test(table_matches_the_bitwise_definition),
        cmocka_unit_test(whole_message_with_its_crc_is_zero_and_every_bit_error_is_caught),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
