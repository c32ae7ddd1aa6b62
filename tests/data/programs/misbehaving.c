/* A program that breaks the testbench's external-program protocol on purpose
 * (tests/test_program_filter.py): identity answers "1,0,0,0" except as its mode says.
 *
 *   misbehaving MODE [K] [--binary]
 *
 * Sample k (0-based) is answered normally while k < K (default 3); from sample K on, MODE:
 *   ok       answer every sample (and exit 0 at end of input)
 *   crash    die of SIGSEGV at sample K
 *   exit3    print one line on stderr, exit with status 3 at sample K
 *   few      stop answering (keep reading); exit 0 at end of input
 *   early    stop reading and exit 0 at sample K
 *   many     answer every sample from K on twice
 *   nan      answer sample K with a NaN quaternion
 *   nonunit  answer sample K with (1.5, 0, 0, 0)
 *   garbage  answer sample K with "hello world"
 *   badnum   answer sample K with "1,0,0,1e" (four fields, one not a number)
 *   hang     stop at sample K and sleep forever
 *   noexit   answer everything, then ignore the end of input and sleep forever
 *   stderr   answer everything, and write one stderr line per sample
 *   tlog     answer everything, and write each sample's t on stderr (C99 "%a", exact)
 *   huge     at sample K write bytes without end (no newline, or endless records)
 *   partial  at sample K write half an answer (16 bytes, or "1,0,") and exit 0
 *   fork     at sample K start a child that keeps stdout open and sleeps, print its pid on
 *            stderr, and exit with status 3
 */
#include <errno.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static int binary = 0;

static void write_all(const void *p, size_t n) {
    const char *c = p;
    while (n > 0) {
        ssize_t w = write(1, c, n);
        if (w < 0) {
            if (errno == EINTR) continue;
            exit(1);
        }
        c += w;
        n -= (size_t)w;
    }
}

static void answer(double w, double x, double y, double z) {
    if (binary) {
        double q[4] = {w, x, y, z};
        write_all(q, sizeof q);
    } else {
        char line[128];
        int n = snprintf(line, sizeof line, "%.17g,%.17g,%.17g,%.17g\n", w, x, y, z);
        write_all(line, (size_t)n);
    }
}

static void sleep_forever(void) {
    for (;;) pause();
}

static double t_in; /* t of the last sample read */

/* one sample in: 1 on success, 0 at end of input */
static int read_sample(void) {
    if (binary) {
        char rec[56];
        size_t have = 0;
        while (have < sizeof rec) {
            ssize_t r = read(0, rec + have, sizeof rec - have);
            if (r < 0 && errno == EINTR) continue;
            if (r <= 0) return 0;
            have += (size_t)r;
        }
        memcpy(&t_in, rec, sizeof t_in);
        return 1;
    }
    /* text: unbuffered byte reads, so that nothing beyond this line is consumed */
    char line[4096];
    size_t len = 0;
    for (;;) {
        char c;
        ssize_t r = read(0, &c, 1);
        if (r < 0 && errno == EINTR) continue;
        if (r <= 0) return 0;
        if (c == '\n') break;
        if (len + 1 < sizeof line) line[len++] = c;
    }
    line[len] = '\0';
    t_in = strtod(line, NULL);
    return 1;
}

int main(int argc, char **argv) {
    if (argc < 2) {
        fprintf(stderr, "usage: misbehaving MODE [K] [--binary]\n");
        return 2;
    }
    const char *mode = argv[1];
    long K = 3;
    for (int i = 2; i < argc; i++) {
        if (strcmp(argv[i], "--binary") == 0) binary = 1;
        else K = strtol(argv[i], NULL, 10);
    }
    for (long k = 0; read_sample(); k++) {
        if (strcmp(mode, "stderr") == 0) fprintf(stderr, "misbehaving: sample %ld\n", k);
        if (strcmp(mode, "tlog") == 0) fprintf(stderr, "%a\n", t_in);
        if (k < K || strcmp(mode, "ok") == 0 || strcmp(mode, "stderr") == 0 ||
            strcmp(mode, "tlog") == 0 || strcmp(mode, "noexit") == 0) {
            answer(1.0, 0.0, 0.0, 0.0);
            continue;
        }
        if (strcmp(mode, "crash") == 0) {
            raise(SIGSEGV);
        } else if (strcmp(mode, "exit3") == 0) {
            fprintf(stderr, "misbehaving: giving up at sample %ld\n", k);
            return 3;
        } else if (strcmp(mode, "few") == 0) {
            continue;
        } else if (strcmp(mode, "early") == 0) {
            return 0;
        } else if (strcmp(mode, "many") == 0) {
            answer(1.0, 0.0, 0.0, 0.0);
            answer(1.0, 0.0, 0.0, 0.0);
        } else if (strcmp(mode, "nan") == 0) {
            answer(NAN, 0.0, 0.0, 0.0);
        } else if (strcmp(mode, "nonunit") == 0) {
            answer(1.5, 0.0, 0.0, 0.0);
        } else if (strcmp(mode, "garbage") == 0) {
            write_all("hello world\n", 12);
        } else if (strcmp(mode, "partial") == 0) {
            if (binary) {
                double half[2] = {1.0, 0.0};
                write_all(half, sizeof half);
            } else {
                write_all("1,0,", 4);
            }
            return 0;
        } else if (strcmp(mode, "badnum") == 0) {
            write_all("1,0,0,1e\n", 9);
        } else if (strcmp(mode, "hang") == 0) {
            sleep_forever();
        } else if (strcmp(mode, "huge") == 0) {
            char block[4096];
            memset(block, binary ? 0 : 'x', sizeof block);
            for (;;) write_all(block, sizeof block);
        } else if (strcmp(mode, "fork") == 0) {
            pid_t child = fork();
            if (child == 0) sleep_forever();
            fprintf(stderr, "misbehaving: child %ld\n", (long)child);
            return 3;
        } else {
            fprintf(stderr, "misbehaving: unknown mode %s\n", mode);
            return 2;
        }
    }
    if (strcmp(mode, "noexit") == 0) sleep_forever();
    return 0;
}
