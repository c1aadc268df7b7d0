/*
 * boot_harness.c - a simulated Arduino Mega 2560 as avrdude sees it (Debian's libsimavr 1.6):
 * the stock stk500v2 bootloader in the boot section, the chip started from the boot reset
 * vector (the Mega's BOOTRST fuse), UART0 bridged to a pseudo-terminal at the line rate, the
 * simulation paced to the wall clock, and the Mega's auto-reset (DTR through a capacitor to
 * RESET) modelled as a reset whenever a program opens the pty.
 *
 *   boot_harness BOOTLOADER.hex [--link PATH] [--app APP.hex] [--baud N]
 *
 * Events on stdout, one per line:
 *   pty <path>                 the pty's slave (and the symlink, when --link was given)
 *   reset <cycle> <why>        power-on | open (the port was opened: DTR) | command; the chip
 *                              then waits its start-up time (16K CK + 65 ms, the Mega's fuses)
 *                              before the bootloader's first instruction, bytes meanwhile lost
 *   open <cycle> / close <cycle>   a program opened / closed the pty
 *   lost <cycle> <n>           n bytes from the pty arrived while the chip was starting: dropped
 *   app <cycle>                the PC left the boot section for the application
 *   blank <cycle>              it found erased flash instead and ran through it into the boot
 *                              section again (as the chip does: 0xFFFF executes as a no-op)
 *   halt <cycle> <state>       the simulated CPU stopped (crash)
 * Commands on stdin:
 *   dump <file>                write the application section (flash below the boot section) raw
 *                              to <file>, answer "dumped <bytes>"
 *   reset                      reset the chip now
 *   quit
 *
 * The pty's other side sees what a Mega's USB-serial bridge would give it: bytes reach the
 * AVR's UART one per byte time at --baud (default 115200, 8N1: 10 bit times), held while
 * simavr's receive FIFO signals XOFF (no overrun is modelled); the AVR's transmitted bytes go
 * to the pty as simavr's UART emits them. A Linux pty has no modem lines (avrdude's DTR
 * toggle fails with ENOTTY), so the reset is taken from the open itself: the pty master
 * reports POLLHUP while no program holds the slave open.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <pty.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_cycle_timers.h"
#include "sim_hex.h"

#define F_CPU 16000000u
#define BOOT_START 0x3E000u /* byte address: BOOTSZ = 4096 words, as the Mega's fuses (hfuse 0xD8) */
#define UCSR0B_ADDR 0xC1
#define RXEN0_BIT 4
#define SLICE_CYCLES (F_CPU / 1000u) /* run 1 ms of simulated time between looks at the pty */
#define RXQ_SIZE (1u << 16)
/* The Mega's fuses (lfuse 0xFF: crystal, SUT = 11) hold the chip 16K CK + 65 ms after a reset
 * before the first instruction; bytes arriving meanwhile are lost. */
#define STARTUP_CYCLES (16384u + 65u * (F_CPU / 1000u))

static avr_t *avr;
static FILE *out; /* events: the original stdout (simavr prints its messages on fd 1) */
static int master = -1;
static int slave_open;
static uint64_t byte_cycles;

/* ---- pty -> UART0, one byte per byte time ---------------------------------------------- */

static uint8_t rxq[RXQ_SIZE];
static uint32_t rxq_head, rxq_tail;
static int uart_xoff, feeding;
static avr_irq_t *uart_in;

static avr_cycle_count_t feed_timer(avr_t *a, avr_cycle_count_t when, void *param) {
    (void)a;
    (void)param;
    if (rxq_tail == rxq_head) {
        feeding = 0;
        return 0;
    }
    if (!uart_xoff && (avr->data[UCSR0B_ADDR] & (1u << RXEN0_BIT))) {
        const uint8_t b = rxq[rxq_tail];
        rxq_tail = (rxq_tail + 1u) & (RXQ_SIZE - 1u);
        avr_raise_irq(uart_in, b);
    }
    return when + byte_cycles;
}

static uint64_t held_until;

static void rx_queue(const uint8_t *buf, size_t n) {
    if (avr->cycle < held_until) { /* the chip is still starting: the UART is not listening */
        fprintf(out, "lost %llu %zu\n", (unsigned long long)avr->cycle, n);
        return;
    }
    for (size_t i = 0; i < n; i++) {
        const uint32_t next = (rxq_head + 1u) & (RXQ_SIZE - 1u);
        if (next == rxq_tail) break; /* 64 KiB in flight: cannot happen with stk500v2's replies */
        rxq[rxq_head] = buf[i];
        rxq_head = next;
    }
    if (!feeding && rxq_tail != rxq_head) {
        feeding = 1;
        avr_cycle_timer_register(avr, byte_cycles, feed_timer, NULL);
    }
}

static void uart_xon_cb(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)value;
    (void)param;
    uart_xoff = 0;
}

static void uart_xoff_cb(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    uart_xoff = value ? 1 : 0;
}

/* ---- UART0 -> pty ------------------------------------------------------------------------- */

static uint8_t txq[RXQ_SIZE];
static uint32_t txq_head, txq_tail;

static void tx_flush(void) {
    while (txq_tail != txq_head) {
        const uint32_t end = txq_head > txq_tail ? txq_head : RXQ_SIZE;
        const ssize_t n = write(master, txq + txq_tail, end - txq_tail);
        if (n <= 0) {
            if (n < 0 && errno == EIO) txq_tail = txq_head; /* nobody listening: the bytes are lost */
            return;
        }
        txq_tail = (txq_tail + (uint32_t)n) & (RXQ_SIZE - 1u);
    }
}

static void uart_out_cb(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    if (!slave_open) return; /* a closed port: the bytes go nowhere, as on the USB bridge */
    const uint32_t next = (txq_head + 1u) & (RXQ_SIZE - 1u);
    if (next == txq_tail) return;
    txq[txq_head] = (uint8_t)value;
    txq_head = next;
}

/* ---- chip ----------------------------------------------------------------------------------- */

static void no_sleep(avr_t *a, avr_cycle_count_t how_long) {
    (void)a;
    (void)how_long; /* the wall-clock pacing below does the waiting */
}

/* held_until: the chip is in reset or its start-up delay until this cycle */

static void chip_reset(const char *why) {
    avr_reset(avr);       /* also empties simavr's cycle-timer pool: the feed timer is gone */
    avr->pc = BOOT_START; /* BOOTRST programmed: the reset vector is the boot section's start */
    rxq_tail = rxq_head;  /* bytes in flight during a reset are lost */
    uart_xoff = 0;
    feeding = 0;
    held_until = avr->cycle + STARTUP_CYCLES;
    fprintf(out, "reset %llu %s\n", (unsigned long long)avr->cycle, why);
}

static int load_hex(const char *path, int boot) {
    ihex_chunk_p chunks = NULL;
    const int n = read_ihex_chunks(path, &chunks);
    if (n <= 0) {
        fprintf(stderr, "boot_harness: cannot read %s as Intel hex\n", path);
        return -1;
    }
    for (int i = 0; i < n; i++) {
        const uint32_t a = chunks[i].baseaddr, sz = chunks[i].size;
        if (a + sz > avr->flashend + 1u || (boot && a < BOOT_START) || (!boot && a + sz > BOOT_START)) {
            fprintf(stderr, "boot_harness: %s: data at 0x%05x..0x%05x outside the %s section\n", path, a, a + sz,
                    boot ? "boot" : "application");
            free_ihex_chunks(chunks);
            return -1;
        }
        memcpy(avr->flash + a, chunks[i].data, sz);
    }
    free_ihex_chunks(chunks);
    return 0;
}

static int in_boot = 1;

static int run_slice(uint64_t cycles) {
    const uint64_t target = avr->cycle + cycles;
    if (avr->cycle < held_until) { /* start-up delay: time passes, nothing runs */
        avr->cycle = held_until < target ? held_until : target;
        return 0;
    }
    while (avr->cycle < target) {
        const int st = avr_run(avr);
        if (st == cpu_Done || st == cpu_Crashed) {
            fprintf(out, "halt %llu %s\n", (unsigned long long)avr->cycle, st == cpu_Done ? "done" : "crashed");
            return -1;
        }
        const avr_flashaddr_t pc = avr->pc;
        if (pc < BOOT_START) {
            if (avr->flash[pc] == 0xFF && avr->flash[pc + 1] == 0xFF) {
                /* erased flash up to the boot section: ~127 k no-ops (8 ms) on the chip */
                fprintf(out, "blank %llu\n", (unsigned long long)avr->cycle);
                avr->pc = BOOT_START;
            } else if (in_boot) {
                in_boot = 0;
                fprintf(out, "app %llu\n", (unsigned long long)avr->cycle);
            }
        }
        if (avr->pc >= BOOT_START) in_boot = 1;
    }
    return 0;
}

/* ---- main loop ------------------------------------------------------------------------------ */

static double now_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static int command(char *line) {
    char arg[4096];
    if (!strncmp(line, "quit", 4)) return 1;
    if (!strncmp(line, "reset", 5)) {
        chip_reset("command");
    } else if (sscanf(line, "dump %4095s", arg) == 1) {
        FILE *f = fopen(arg, "wb");
        if (!f || fwrite(avr->flash, 1, BOOT_START, f) != BOOT_START) {
            fprintf(out, "err cannot write %s\n", arg);
        } else {
            fprintf(out, "dumped %u\n", BOOT_START);
        }
        if (f) fclose(f);
    } else {
        fprintf(out, "err bad command: %s", line);
    }
    return 0;
}

int main(int argc, char **argv) {
    const char *boot = NULL, *app = NULL, *link_path = NULL;
    unsigned baud = 115200;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--link") && i + 1 < argc) {
            link_path = argv[++i];
        } else if (!strcmp(argv[i], "--app") && i + 1 < argc) {
            app = argv[++i];
        } else if (!strcmp(argv[i], "--baud") && i + 1 < argc) {
            baud = (unsigned)strtoul(argv[++i], NULL, 10);
        } else if (!boot && argv[i][0] != '-') {
            boot = argv[i];
        } else {
            boot = NULL;
            break;
        }
    }
    if (!boot || baud < 300) {
        fprintf(stderr, "usage: %s BOOTLOADER.hex [--link PATH] [--app APP.hex] [--baud N]\n", argv[0]);
        return 2;
    }
    out = fdopen(dup(STDOUT_FILENO), "w");
    dup2(STDERR_FILENO, STDOUT_FILENO);
    setvbuf(out, NULL, _IOLBF, 0);

    avr = avr_make_mcu_by_name("atmega2560");
    if (!avr) return 1;
    avr_init(avr);
    avr->frequency = F_CPU;
    avr->sleep = no_sleep;
    avr->log = 1;
    if (load_hex(boot, 1) || (app && load_hex(app, 0))) return 1;
    avr->codeend = avr->flashend;
    avr->reset_pc = BOOT_START;
    byte_cycles = (uint64_t)F_CPU * 10u / baud;

    uint32_t flags = 0; /* no console echo, no usleep() while the code polls the UART */
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_out_cb, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), uart_xon_cb, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), uart_xoff_cb, NULL);

    int slave = -1;
    if (openpty(&master, &slave, NULL, NULL, NULL) < 0) {
        perror("openpty");
        return 1;
    }
    struct termios t;
    tcgetattr(slave, &t);
    cfmakeraw(&t);
    tcsetattr(slave, TCSANOW, &t);
    const char *name = ttyname(slave);
    char path[256];
    snprintf(path, sizeof path, "%s", name ? name : "?");
    close(slave); /* from now on POLLHUP on the master <=> no program has the port open */
    fcntl(master, F_SETFL, fcntl(master, F_GETFL) | O_NONBLOCK);
    if (link_path) {
        unlink(link_path);
        if (symlink(path, link_path)) {
            perror(link_path);
            return 1;
        }
    }
    fprintf(out, "pty %s\n", path);
    chip_reset("power-on");

    const double wall0 = now_s();
    const uint64_t cycle0 = avr->cycle;
    char line[8192];
    size_t line_len = 0;
    int rc = 0;
    for (;;) {
        struct pollfd pf[2] = {{master, POLLIN, 0}, {STDIN_FILENO, POLLIN, 0}};
        poll(pf, 2, 0);
        const int open_now = !(pf[0].revents & POLLHUP);
        if (open_now != slave_open) {
            slave_open = open_now;
            fprintf(out, "%s %llu\n", open_now ? "open" : "close", (unsigned long long)avr->cycle);
            if (open_now) {
                chip_reset("open");
            } else {
                txq_tail = txq_head;
            }
        }
        if (open_now && (pf[0].revents & POLLIN)) {
            uint8_t buf[4096];
            const ssize_t n = read(master, buf, sizeof buf);
            if (n > 0) rx_queue(buf, (size_t)n);
        }
        if (pf[1].revents & (POLLIN | POLLHUP)) {
            char c;
            const ssize_t n = read(STDIN_FILENO, &c, 1);
            if (n <= 0) break; /* the driver went away */
            if (c == '\n' || line_len == sizeof line - 1) {
                line[line_len] = 0;
                line_len = 0;
                if (command(line)) break;
            } else {
                line[line_len++] = c;
            }
            continue; /* the rest of the line first */
        }
        if (run_slice(SLICE_CYCLES)) {
            rc = 1;
            break;
        }
        tx_flush();
        const double ahead = (double)(avr->cycle - cycle0) / F_CPU - (now_s() - wall0);
        if (ahead > 0) {
            struct pollfd w[2] = {{open_now ? master : -1, POLLIN, 0}, {STDIN_FILENO, POLLIN, 0}};
            poll(w, 2, (int)(ahead * 1000.0) + 1);
        }
    }
    fflush(out);
    if (link_path) unlink(link_path);
    return rc;
}
