/*
 * pil_harness.c - processor-in-the-loop: the real firmware ELF on a simulated ATmega2560
 * (Debian's libsimavr 1.6), wired to a driver process through stdin/stdout.
 *
 *   pil_harness firmware.elf            then commands on stdin, one per line
 *
 * The simulated AVR only runs inside `run`, so everything happens in simulated time (the
 * harness's cycle counter, 16 MHz) and a run is deterministic: same commands, same bytes.
 * The pin map is not repeated here: the driver (tools/avr/pil/pil.py) reads pins.h and
 * names pins as <PORT><bit>, e.g. "H4".
 *
 * Commands
 *   watch <name> <Pb>          report changes of an output pin:  pin <name> <cycle> <0|1>
 *   step <Pb>                  the control-step debug pin:       step <rise> <fall> <isr cycles>
 *                              (isr cycles: interrupts served while the pin was high)
 *   cs <Pb>                    the DAC chip select: SPI bytes between CS low and CS high
 *                              make one word:                    dac <cycle> <hex word> <nbytes>
 *   set <Pb> <0|1>             drive an input pin
 *   setport <P> <hex>          drive the 8 pins of a port
 *   quadpins <Pb> <Pb>         pins of quadrature channels A and B
 *   quad <ab>                  set both channel levels at once (ab = A<<1 | B; may be illegal)
 *   quadto <count> <cycles>    walk the encoder from its current count to <count>, one x4 edge
 *                              every <cycles> cycles (the first one <cycles> from now)
 *   rx <hex>                   bytes for UART0, delivered at the UART's pace (XON/XOFF)
 *   run <cycles>               run; events as above, UART output as  tx <hex>,
 *                              then  done <cycle> <awake cycles> <spi bytes> <quad count>
 *   eewrite <cycles>           EEPROM programming time per byte written (default 52736 = 3.3 ms,
 *                              the ATmega2560 datasheet's 26368 cycles of its 8 MHz oscillator;
 *                              simavr itself finishes a write at once); 0 = instant
 *   stats                      isr <vec> <count> <total> <min> <max>  per vector served, then  end;
 *                              cycles from acceptance (5-cycle response) to RETI inclusive
 *   statsreset                 zero those counters
 *   poke <addr> <hex>          write a data-space byte (e.g. before the first run: the register state a
 *                              bootloader leaves behind)
 *   sp                         the lowest stack pointer seen since start:  sp <lowest> <RAMEND>
 *   isrlog <vec>               report every entry of that interrupt vector:  ientry <vec> <cycle> <pc>
 *                              (the cycle its vector slot is reached, i.e. after the 5-cycle response;
 *                              pc: byte address of the last instruction run before it, or the SLEEP)
 *   wdr                        watchdog kicks (WDR instructions executed) since the last wdrreset:
 *                              wdr <count> <longest gap between kicks, cycles> <cycle of the last kick>
 *                              (the first gap of a window counts from the last kick before it)
 *   wdrreset                   start a new window for wdr
 *   ioff                       the longest stretch the main program held interrupts off (I clear outside
 *                              an ISR) since the last ioffreset:  ioff <cycles> <pc of its first> <pc of its
 *                              last instruction> (byte addresses; cycles from the instruction that cleared I
 *                              to the one that set it again, both included)
 *   ioffreset                  start a new window for ioff
 *   profile <0|1>              stop / start adding the cycles of every instruction run to its address
 *   profdump                   prof <pc> <cycles> per address run since the last profreset (byte
 *                              addresses; interrupts included), then  end
 *   profreset                  zero the profile
 *   quit
 *
 * Errors: "err <text>". A crash or the firmware stopping prints "halt <cycle> <state>".
 */
#include <ctype.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "avr_ioport.h"
#include "avr_spi.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_cycle_timers.h"
#include "sim_elf.h"
#include "sim_irq.h"

#define F_CPU 16000000u
#define MAX_WATCH 16
#define RXQ_SIZE (1u << 16)
#define UCSR0B_ADDR 0xC1
#define RXEN0_BIT 4
#define OPCODE_RETI 0x9518u
#define OPCODE_WDR 0x95A8u
#define AVR_INT_RESPONSE 5 /* cycles to accept an interrupt (3-byte PC) */
#define AVR_RETI 5

static avr_t *avr;
static FILE *out; /* the protocol stream: the original stdout (simavr prints on fd 1) */

/* ---- pins ------------------------------------------------------------------------------- */

typedef struct {
    char port;
    int bit;
} pinref_t;

static int parse_pin(const char *s, pinref_t *p) {
    if (!s || !isupper((unsigned char)s[0]) || s[1] < '0' || s[1] > '7' || s[2]) return -1;
    p->port = s[0];
    p->bit = s[1] - '0';
    return 0;
}

static avr_irq_t *pin_irq(pinref_t p) {
    return avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(p.port), IOPORT_IRQ_PIN0 + p.bit);
}

typedef struct {
    char name[24];
    int last;
} watch_t;
static watch_t watches[MAX_WATCH];
static int n_watches;

static void watch_cb(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    watch_t *w = (watch_t *)param;
    const int v = value ? 1 : 0;
    if (v == w->last) return;
    w->last = v;
    fprintf(out, "pin %s %llu %d\n", w->name, (unsigned long long)avr->cycle, v);
}

/* debug step pin */
static uint64_t step_rise;
static int step_level;
static uint64_t isr_cycles_in_step;
static void step_cb(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    const int v = value ? 1 : 0;
    if (v == step_level) return;
    step_level = v;
    if (v) {
        step_rise = avr->cycle;
        isr_cycles_in_step = 0;
    } else {
        fprintf(out, "step %llu %llu %llu\n", (unsigned long long)step_rise, (unsigned long long)avr->cycle,
                (unsigned long long)isr_cycles_in_step);
    }
}

/* ---- SPI: DAC words --------------------------------------------------------------------- */

static int cs_level = 1, cs_configured;
static uint32_t spi_word;
static int spi_nbytes;
static uint64_t spi_bytes_total;

static void cs_cb(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    const int v = value ? 1 : 0;
    if (v == cs_level) return;
    cs_level = v;
    if (!v) {
        spi_word = 0;
        spi_nbytes = 0;
    } else if (spi_nbytes) {
        fprintf(out, "dac %llu %04x %d\n", (unsigned long long)avr->cycle, (unsigned)(spi_word & 0xFFFFu),
                spi_nbytes);
    }
}

static void spi_out_cb(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    spi_bytes_total++;
    if (cs_configured && cs_level) return; /* not addressed to the DAC */
    spi_word = (spi_word << 8) | (value & 0xFFu);
    spi_nbytes++;
}

/* ---- UART0 ------------------------------------------------------------------------------ */

static uint8_t rxq[RXQ_SIZE];
static uint32_t rxq_head, rxq_tail;
static int uart_xoff;
static avr_irq_t *uart_in;
static uint8_t txbuf[4096];
static size_t txlen;

static void tx_flush(void) {
    if (!txlen) return;
    fputs("tx ", out);
    for (size_t i = 0; i < txlen; i++) fprintf(out, "%02x", txbuf[i]);
    fputc('\n', out);
    txlen = 0;
}

static void uart_out_cb(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    if (txlen == sizeof txbuf) tx_flush();
    txbuf[txlen++] = (uint8_t)value;
}

static void uart_feed(void) {
    if (!(avr->data[UCSR0B_ADDR] & (1u << RXEN0_BIT))) return; /* bytes would be dropped */
    while (!uart_xoff && rxq_tail != rxq_head) {
        const uint8_t b = rxq[rxq_tail];
        rxq_tail = (rxq_tail + 1u) & (RXQ_SIZE - 1u);
        avr_raise_irq(uart_in, b); /* may raise XOFF re-entrantly */
    }
}

static void uart_xon_cb(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    (void)value;
    uart_xoff = 0;
    uart_feed();
}

static void uart_xoff_cb(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    uart_xoff = value ? 1 : 0;
}

/* ---- quadrature ------------------------------------------------------------------------- */

static pinref_t quad_a, quad_b;
static int quad_configured;
static int64_t quad_count, quad_target;
static uint64_t quad_interval;
static int quad_ab_now;
static const uint8_t quad_seq[4] = {0u, 1u, 3u, 2u}; /* +x: 00 -> 01 -> 11 -> 10 (B leads A) */

static void quad_apply(int ab) {
    const int a = (ab >> 1) & 1, b = ab & 1;
    if (a != ((quad_ab_now >> 1) & 1)) avr_raise_irq(pin_irq(quad_a), a);
    if (b != (quad_ab_now & 1)) avr_raise_irq(pin_irq(quad_b), b);
    quad_ab_now = ab;
}

static avr_cycle_count_t quad_timer(avr_t *a, avr_cycle_count_t when, void *param) {
    (void)a;
    (void)param;
    if (quad_count == quad_target) return 0;
    quad_count += quad_target > quad_count ? 1 : -1;
    quad_apply(quad_seq[quad_count & 3]);
    return quad_count == quad_target ? 0 : when + quad_interval;
}

/* ---- EEPROM programming time ---------------------------------------------------------------
 * simavr 1.6 stores an EEPROM byte and clears EEPE in the same instruction, so a firmware that
 * waits for EEPE (eeprom_busy_wait) never waits. This second writer of EECR (simavr calls every
 * registered writer of an address, its own EEPROM module first) sets EEPE again after a write
 * (EEMPE and EEPE written together) and clears it after the chip's programming time. */
#define EECR_ADDR 0x3F
#define EEPE_BIT 1
#define EEMPE_BIT 2
static uint64_t eeprom_write_cycles = 52736;
static uint64_t eeprom_writes;

static avr_cycle_count_t eeprom_done(avr_t *a, avr_cycle_count_t when, void *param) {
    (void)when;
    (void)param;
    a->data[EECR_ADDR] &= (uint8_t)~(1u << EEPE_BIT);
    return 0;
}

static void eecr_write_cb(avr_t *a, avr_io_addr_t addr, uint8_t v, void *param) {
    (void)addr;
    (void)param;
    if (!(v & (1u << EEPE_BIT)) || !(v & (1u << EEMPE_BIT))) return;
    eeprom_writes++;
    if (!eeprom_write_cycles) return;
    a->data[EECR_ADDR] |= (uint8_t)(1u << EEPE_BIT);
    avr_cycle_timer_cancel(a, eeprom_done, NULL);
    avr_cycle_timer_register(a, eeprom_write_cycles, eeprom_done, NULL);
}

/* ---- interrupt profiling ----------------------------------------------------------------
 * Every interrupt: entry = the PC arriving at a vector slot (2-word slots, 57 vectors on the
 * ATmega2560; nothing else jumps there), exit = its RETI. Cycles counted = the 5-cycle
 * response + the instructions executed from the slot's JMP to RETI (5 cycles) inclusive. The
 * firmware does not nest interrupts. */

#define N_VECTORS 57

typedef struct {
    uint64_t count, total, min, max;
} isr_prof_t;
static isr_prof_t isrs[N_VECTORS];
static int in_isr = -1;
static uint8_t isr_log[N_VECTORS];
static uint64_t isr_acc;

static int vector_at(avr_flashaddr_t pc) {
    if (pc == 0 || pc >= N_VECTORS * 4 || (pc & 3)) return -1;
    return (int)(pc / 4);
}

/* ---- run -------------------------------------------------------------------------------- */

static uint64_t awake_total;
/* watchdog kicks: every WDR executed */
static uint64_t wdr_count, wdr_last, wdr_max_gap;
static uint16_t sp_lowest = 0xFFFF;
#define SPL_ADDR 0x5D
#define RAMEND_2560 0x21FF

/* interrupts held off outside an ISR (cli ... sei / SREG restore) */
static int ioff_on;
static uint64_t ioff_start, ioff_max;
static avr_flashaddr_t ioff_pc, ioff_max_pc0, ioff_max_pc1;

/* cycles per instruction address (word index), while profiling */
#define FLASH_WORDS (256u * 1024u / 2u)
static uint64_t *prof;
static int profiling;

static void no_sleep(avr_t *a, avr_cycle_count_t how_long) {
    (void)a;
    (void)how_long; /* simulated time only: never wait for the wall clock */
}

static int run_until(uint64_t target) {
    while (avr->cycle < target) {
        const uint64_t c0 = avr->cycle;
        const int st0 = avr->state;
        const avr_flashaddr_t pc0 = avr->pc;
        const int st = avr_run(avr);
        const uint64_t d = avr->cycle - c0;
        if (st0 == cpu_Running) awake_total += d;
        const uint16_t sp = (uint16_t)(avr->data[SPL_ADDR] | (avr->data[SPL_ADDR + 1] << 8));
        if (sp < sp_lowest && sp > 0x200u) sp_lowest = sp; /* above the registers: set up by the C runtime */

        if (st0 == cpu_Running && (uint16_t)(avr->flash[pc0] | (avr->flash[pc0 + 1] << 8)) == OPCODE_WDR) {
            if (avr->cycle - wdr_last > wdr_max_gap) wdr_max_gap = avr->cycle - wdr_last;
            wdr_last = avr->cycle;
            wdr_count++;
        }
        if (in_isr >= 0) {
            const uint16_t op = (uint16_t)(avr->flash[pc0] | (avr->flash[pc0 + 1] << 8));
            if (op == OPCODE_RETI) {
                const uint64_t c = isr_acc + AVR_RETI;
                isr_prof_t *p = &isrs[in_isr];
                p->count++;
                p->total += c;
                if (!p->min || c < p->min) p->min = c;
                if (c > p->max) p->max = c;
                if (step_level) isr_cycles_in_step += c;
                in_isr = -1;
            } else {
                isr_acc += d;
            }
        }
        if (in_isr < 0 && avr->pc != pc0) {
            const int v = vector_at(avr->pc);
            if (v > 0) {
                in_isr = v;
                isr_acc = AVR_INT_RESPONSE;
                if (isr_log[v])
                    fprintf(out, "ientry %d %llu %lu\n", v, (unsigned long long)avr->cycle, (unsigned long)pc0);
            }
        }
        if (profiling && st0 == cpu_Running) prof[(pc0 / 2u) % FLASH_WORDS] += d;
        if (st0 == cpu_Running) {
            const int off = in_isr < 0 && !avr->sreg[S_I];
            if (off && !ioff_on) {
                ioff_on = 1;
                ioff_start = c0;
                ioff_pc = pc0;
            } else if (!off && ioff_on) {
                ioff_on = 0;
                if (avr->cycle - ioff_start > ioff_max) {
                    ioff_max = avr->cycle - ioff_start;
                    ioff_max_pc0 = ioff_pc;
                    ioff_max_pc1 = pc0;
                }
            }
        }
        if (avr->pc == 0 && pc0 != 0) fprintf(out, "reset %llu\n", (unsigned long long)avr->cycle);
        if (st == cpu_Done || st == cpu_Crashed) {
            tx_flush();
            fprintf(out, "halt %llu %s\n", (unsigned long long)avr->cycle, st == cpu_Done ? "done" : "crashed");
            return -1;
        }
        if (!uart_xoff && rxq_tail != rxq_head) uart_feed();
    }
    return 0;
}

/* ---- commands --------------------------------------------------------------------------- */

static int hexval(int c) {
    if (c >= '0' && c <= '9') return c - '0';
    c = tolower(c);
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    return -1;
}

static void command(char *line) {
    char *save = NULL;
    char *cmd = strtok_r(line, " \t\r\n", &save);
    if (!cmd) return;
    char *a1 = strtok_r(NULL, " \t\r\n", &save);
    char *a2 = strtok_r(NULL, " \t\r\n", &save);
    pinref_t p;

    if (!strcmp(cmd, "run")) {
        if (!a1) goto bad;
        const uint64_t n = strtoull(a1, NULL, 0);
        run_until(avr->cycle + n);
        tx_flush();
        fprintf(out, "done %llu %llu %llu %lld\n", (unsigned long long)avr->cycle, (unsigned long long)awake_total,
                (unsigned long long)spi_bytes_total, (long long)quad_count);
    } else if (!strcmp(cmd, "rx")) {
        if (!a1) goto bad;
        for (size_t i = 0; a1[i] && a1[i + 1]; i += 2) {
            const int hi = hexval(a1[i]), lo = hexval(a1[i + 1]);
            if (hi < 0 || lo < 0) goto bad;
            const uint32_t next = (rxq_head + 1u) & (RXQ_SIZE - 1u);
            if (next == rxq_tail) {
                fprintf(out, "err rx queue full\n");
                break;
            }
            rxq[rxq_head] = (uint8_t)(hi << 4 | lo);
            rxq_head = next;
        }
        uart_feed();
    } else if (!strcmp(cmd, "set")) {
        if (parse_pin(a1, &p) || !a2) goto bad;
        avr_raise_irq(pin_irq(p), atoi(a2) ? 1 : 0);
    } else if (!strcmp(cmd, "setport")) {
        if (!a1 || !isupper((unsigned char)a1[0]) || a1[1] || !a2) goto bad;
        const unsigned v = (unsigned)strtoul(a2, NULL, 16);
        for (int b = 0; b < 8; b++)
            avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(a1[0]), IOPORT_IRQ_PIN0 + b), (v >> b) & 1u);
    } else if (!strcmp(cmd, "watch")) {
        if (!a1 || parse_pin(a2, &p) || n_watches == MAX_WATCH) goto bad;
        watch_t *w = &watches[n_watches++];
        snprintf(w->name, sizeof w->name, "%s", a1);
        w->last = -1;
        avr_irq_register_notify(pin_irq(p), watch_cb, w);
    } else if (!strcmp(cmd, "step")) {
        if (parse_pin(a1, &p)) goto bad;
        avr_irq_register_notify(pin_irq(p), step_cb, NULL);
    } else if (!strcmp(cmd, "cs")) {
        if (parse_pin(a1, &p)) goto bad;
        cs_configured = 1;
        avr_irq_register_notify(pin_irq(p), cs_cb, NULL);
    } else if (!strcmp(cmd, "quadpins")) {
        if (parse_pin(a1, &quad_a) || parse_pin(a2, &quad_b)) goto bad;
        quad_configured = 1;
        quad_ab_now = -1;
        avr_raise_irq(pin_irq(quad_a), 0);
        avr_raise_irq(pin_irq(quad_b), 0);
        quad_ab_now = 0;
        quad_count = quad_target = 0;
    } else if (!strcmp(cmd, "quad")) {
        if (!quad_configured || !a1) goto bad;
        quad_apply(atoi(a1) & 3);
    } else if (!strcmp(cmd, "quadto")) {
        if (!quad_configured || !a1 || !a2) goto bad;
        quad_target = strtoll(a1, NULL, 0);
        quad_interval = strtoull(a2, NULL, 0);
        if (quad_interval < 1) quad_interval = 1;
        /* resynchronise on the sequence in case `quad` left the pins elsewhere */
        if (quad_ab_now != quad_seq[quad_count & 3]) quad_apply(quad_seq[quad_count & 3]);
        avr_cycle_timer_cancel(avr, quad_timer, NULL);
        if (quad_target != quad_count) avr_cycle_timer_register(avr, quad_interval, quad_timer, NULL);
    } else if (!strcmp(cmd, "eewrite")) {
        if (!a1) goto bad;
        eeprom_write_cycles = strtoull(a1, NULL, 0);
    } else if (!strcmp(cmd, "stats")) {
        for (int i = 0; i < N_VECTORS; i++)
            if (isrs[i].count)
                fprintf(out, "isr %d %llu %llu %llu %llu\n", i, (unsigned long long)isrs[i].count,
                        (unsigned long long)isrs[i].total, (unsigned long long)isrs[i].min,
                        (unsigned long long)isrs[i].max);
        fprintf(out, "end\n");
    } else if (!strcmp(cmd, "sp")) {
        fprintf(out, "sp %u %u\n", (unsigned)sp_lowest, (unsigned)RAMEND_2560);
    } else if (!strcmp(cmd, "poke")) {
        if (!a1 || !a2) goto bad;
        const unsigned long addr = strtoul(a1, NULL, 0);
        if (addr >= 0x2200u) goto bad; /* ATmega2560 data space: registers, I/O, 8 KiB SRAM */
        avr->data[addr] = (uint8_t)strtoul(a2, NULL, 16);
    } else if (!strcmp(cmd, "isrlog")) {
        const int v = a1 ? atoi(a1) : -1;
        if (v <= 0 || v >= N_VECTORS) goto bad;
        isr_log[v] = 1;
    } else if (!strcmp(cmd, "wdr")) {
        fprintf(out, "wdr %llu %llu %llu\n", (unsigned long long)wdr_count, (unsigned long long)wdr_max_gap,
                (unsigned long long)wdr_last);
    } else if (!strcmp(cmd, "wdrreset")) {
        wdr_count = 0;
        wdr_max_gap = 0;
    } else if (!strcmp(cmd, "ioff")) {
        fprintf(out, "ioff %llu %lu %lu\n", (unsigned long long)ioff_max, (unsigned long)ioff_max_pc0,
                (unsigned long)ioff_max_pc1);
    } else if (!strcmp(cmd, "ioffreset")) {
        ioff_max = 0;
    } else if (!strcmp(cmd, "profile")) {
        if (!a1) goto bad;
        if (!prof) prof = calloc(FLASH_WORDS, sizeof *prof);
        if (!prof) goto bad;
        profiling = atoi(a1) != 0;
    } else if (!strcmp(cmd, "profdump")) {
        for (unsigned i = 0; prof && i < FLASH_WORDS; i++)
            if (prof[i]) fprintf(out, "prof %u %llu\n", 2u * i, (unsigned long long)prof[i]);
        fprintf(out, "end\n");
    } else if (!strcmp(cmd, "profreset")) {
        if (prof) memset(prof, 0, FLASH_WORDS * sizeof *prof);
    } else if (!strcmp(cmd, "statsreset")) {
        memset(isrs, 0, sizeof isrs);
    } else if (!strcmp(cmd, "quit")) {
        fflush(out);
        exit(0);
    } else {
        goto bad;
    }
    return;
bad:
    fprintf(out, "err bad command: %s\n", cmd);
}

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: %s firmware.elf  (commands on stdin; see the source)\n", argv[0]);
        return 2;
    }
    /* simavr writes its messages to stdout: keep the protocol on a private copy of it. */
    out = fdopen(dup(STDOUT_FILENO), "w");
    dup2(STDERR_FILENO, STDOUT_FILENO);
    setvbuf(out, NULL, _IOFBF, 1 << 16);

    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(argv[1], &fw)) {
        fprintf(stderr, "cannot read %s\n", argv[1]);
        return 1;
    }
    strcpy(fw.mmcu, "atmega2560");
    fw.frequency = F_CPU;
    avr = avr_make_mcu_by_name(fw.mmcu);
    if (!avr) return 1;
    avr_init(avr);
    avr_load_firmware(avr, &fw);
    avr->frequency = F_CPU;
    avr->sleep = no_sleep;

    uint32_t flags = 0; /* no console echo, no usleep() when the firmware polls */
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_out_cb, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), uart_xon_cb, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), uart_xoff_cb, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_SPI_GETIRQ(0), SPI_IRQ_OUTPUT), spi_out_cb, NULL);
    avr_register_io_write(avr, EECR_ADDR, eecr_write_cb, NULL);

    fprintf(out, "ready %s\n", fw.mmcu);
    fflush(out);

    char line[1 << 17];
    while (fgets(line, sizeof line, stdin)) {
        command(line);
        fflush(out);
    }
    return 0;
}
