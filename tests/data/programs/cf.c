/* A C port of the testbench's fixed-gain quaternion PI complementary filter
 * (filters/complementary.py ComplementaryFilter, maths in filters/_kernels.py _pi_step), speaking
 * the testbench's external-program protocol (docs/program_protocol.md).
 *
 *   cf [--binary] [--kp KP] [--ki KI] [--gravity G] [--max-dt S] [--h H]
 *
 * Text protocol (default): one line "t,gx,gy,gz,ax,ay,az" in per sample, one line
 * "qw,qx,qy,qz" (%.17g, exact) out per sample. Binary (--binary, or TESTBENCH_PROTOCOL=binary):
 * 7 little-endian float64 in, 4 out per sample. Both answer everything read(2) returned with one
 * write(2) before reading more (the protocol's rule: answer all you have read before blocking).
 *
 * The port follows _pi_step operation for operation (same order, no fast-math, no FMA
 * contraction: compile with -ffp-contract=off), for the default InputPolicy of the CF: free-fall
 * threshold 0.1 g, no sensor ranges (no saturation), gap threshold max_dt = 1 s (exact propagation
 * and tilt re-alignment), dt <= 0 not expected (the bench refuses it). The step of sample k is
 * t_k - t_{k-1}; the first usable sample initialises roll and pitch from its accelerometer.
 * Defaults: kp = 0.707 * 2.35, ki = (kp / 2)^2, g = 9.80665, max_dt = 1, h = 0.3 (filters.gains).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <errno.h>

typedef struct { double w, x, y, z; } quat;

static double KP, KI, GRAVITY, MIN_ACCEL, MAX_DT, H;

/* filter state (ST_* of _kernels): posterior, bias, initialised; plus the last sample's time */
static quat Q = {1.0, 0.0, 0.0, 0.0};
static double BX = 0.0, BY = 0.0, BZ = 0.0;
static int INIT = 0;
static double T_PREV = 0.0;
static int HAVE_T = 0;

static quat quat_mul(quat a, quat b) {
    quat r;
    r.w = a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z;
    r.x = a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y;
    r.y = a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x;
    r.z = a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w;
    return r;
}

static quat quat_normalise(quat q) {
    double inv = 1.0 / sqrt(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z);
    quat r = {q.w * inv, q.x * inv, q.y * inv, q.z * inv};
    return r;
}

/* q (x) exp([0, w dt / 2]) renormalised (_kernels.exp_step) */
static quat exp_step(quat q, double wx, double wy, double wz, double dt) {
    double hx = 0.5 * wx * dt, hy = 0.5 * wy * dt, hz = 0.5 * wz * dt;
    double th2 = hx * hx + hy * hy + hz * hz, s, c;
    if (!(th2 < INFINITY)) return q;
    double th = sqrt(th2);
    if (th < 1e-4) {
        s = 1.0 - th2 / 6.0;
        c = 1.0 - 0.5 * th2 + th2 * th2 / 24.0;
    } else {
        s = sin(th) / th;
        c = cos(th);
    }
    quat d = {c, s * hx, s * hy, s * hz};
    return quat_normalise(quat_mul(q, d));
}

/* v = C_n^b (0, 0, 1) (_kernels._up_in_body) */
static void up_in_body(quat q, double *vx, double *vy, double *vz) {
    *vx = 2.0 * (q.x * q.z - q.w * q.y);
    *vy = 2.0 * (q.y * q.z + q.w * q.x);
    *vz = q.w * q.w - q.x * q.x - q.y * q.y + q.z * q.z;
}

/* heading-0 q_b^n whose up direction in body is the unit m (_kernels.tilt_quaternion) */
static quat tilt_quaternion(double mx, double my, double mz) {
    double pitch = atan2(my, sqrt(mx * mx + mz * mz));
    double roll = atan2(-mx, mz);
    double cp = cos(0.5 * pitch), sp = sin(0.5 * pitch), cr = cos(0.5 * roll), sr = sin(0.5 * roll);
    quat r = {cp * cr, sp * cr, cp * sr, sp * sr};
    return r;
}

/* smallest body rotation making the up direction of q equal the unit m (_kernels.realign) */
static quat realign(quat q, double mx, double my, double mz) {
    double vx, vy, vz;
    up_in_body(q, &vx, &vy, &vz);
    double ex = my * vz - mz * vy, ey = mz * vx - mx * vz, ez = mx * vy - my * vx;
    double s = sqrt(ex * ex + ey * ey + ez * ez);
    double c = mx * vx + my * vy + mz * vz;
    double half = 0.5 * atan2(s, c);
    if (s < 1e-15) {
        if (c > 0.0) return q;
        if (fabs(mx) <= fabs(my) && fabs(mx) <= fabs(mz)) {
            ex = 0.0; ey = mz; ez = -my;
        } else if (fabs(my) <= fabs(mz)) {
            ex = -mz; ey = 0.0; ez = mx;
        } else {
            ex = my; ey = -mx; ez = 0.0;
        }
        s = sqrt(ex * ex + ey * ey + ez * ez);
        half = 0.5 * M_PI;
    }
    double k = sin(half) / s;
    quat d = {cos(half), k * ex, k * ey, k * ez};
    return quat_normalise(quat_mul(q, d));
}

/* one sample of the fixed-gain CF (_kernels._pi_step with adaptive = freeze = 0, no ranges) */
static quat cf_step(double gx, double gy, double gz, double ax, double ay, double az, double dt) {
    double an = sqrt(ax * ax + ay * ay + az * az);
    double alpha = fabs(an / GRAVITY - 1.0);
    int accel_ok = !(!(an < INFINITY) || !(an > 0.0) || an < MIN_ACCEL);
    int gyro_ok = isfinite(gx) && isfinite(gy) && isfinite(gz);
    int gyro_clean = gyro_ok;
    if (!INIT) {
        if (!accel_ok) {
            quat identity = {1.0, 0.0, 0.0, 0.0};
            return identity; /* uninitialised: identity placeholder */
        }
        double inv = 1.0 / an;
        Q = tilt_quaternion(ax * inv, ay * inv, az * inv);
        INIT = 1;
        return Q;
    }
    quat q = Q;
    double bx = BX, by = BY, bz = BZ;
    if (gyro_ok) {
        double wx = (gx - bx) * dt, wy = (gy - by) * dt, wz = (gz - bz) * dt;
        if (wx * wx + wy * wy + wz * wz < INFINITY)
            q = exp_step(q, gx - bx, gy - by, gz - bz, dt);
        else
            gyro_clean = 0;
    }
    double kp = accel_ok ? KP : 0.0;
    if (dt > MAX_DT) {
        if (accel_ok && alpha <= H) {
            double inv = 1.0 / an;
            q = realign(q, ax * inv, ay * inv, az * inv);
        }
    } else if (accel_ok) {
        double inv = 1.0 / an;
        double mx = ax * inv, my = ay * inv, mz = az * inv;
        double vx, vy, vz;
        up_in_body(q, &vx, &vy, &vz);
        double ex = my * vz - mz * vy, ey = mz * vx - mx * vz, ez = mx * vy - my * vx;
        double kidt = KI * dt;
        if (gyro_clean) {
            double nbx = bx - kidt * ex, nby = by - kidt * ey, nbz = bz - kidt * ez;
            if (fabs(nbx) + fabs(nby) + fabs(nbz) < INFINITY) {
                bx = nbx; by = nby; bz = nbz;
            } else {
                kidt = 0.0;
            }
        } else {
            kidt = 0.0;
        }
        double gain = kp + kidt;
        double cx = gain * ex, cy = gain * ey, cz = gain * ez;
        if ((cx * cx + cy * cy + cz * cz) * dt * dt < INFINITY) q = exp_step(q, cx, cy, cz, dt);
    }
    Q = q;
    BX = bx; BY = by; BZ = bz;
    return q;
}

static quat sample(const double *r) {
    double dt = HAVE_T ? r[0] - T_PREV : 0.0;
    T_PREV = r[0];
    HAVE_T = 1;
    return cf_step(r[1], r[2], r[3], r[4], r[5], r[6], dt);
}

static int write_all(const char *p, size_t n) {
    while (n > 0) {
        ssize_t w = write(1, p, n);
        if (w < 0) {
            if (errno == EINTR) continue;
            return -1;
        }
        p += w;
        n -= (size_t)w;
    }
    return 0;
}

/* binary: answer every complete record read before blocking on the next read */
static int run_binary(void) {
    enum { CAP = 8192 };
    static double in[CAP * 7], out[CAP * 4];
    size_t have = 0; /* bytes in `in` */
    for (;;) {
        ssize_t r = read(0, (char *)in + have, sizeof in - have);
        if (r < 0) {
            if (errno == EINTR) continue;
            perror("cf: read");
            return 1;
        }
        if (r == 0) break;
        have += (size_t)r;
        size_t n = have / (7 * sizeof(double));
        for (size_t k = 0; k < n; k++) {
            quat q = sample(in + 7 * k);
            out[4 * k] = q.w; out[4 * k + 1] = q.x; out[4 * k + 2] = q.y; out[4 * k + 3] = q.z;
        }
        if (write_all((const char *)out, n * 4 * sizeof(double)) != 0) {
            perror("cf: write");
            return 1;
        }
        size_t used = n * 7 * sizeof(double);
        memmove(in, (char *)in + used, have - used);
        have -= used;
    }
    if (have != 0) {
        fprintf(stderr, "cf: input ended inside a record\n");
        return 1;
    }
    return 0;
}

/* parse "t,gx,gy,gz,ax,ay,az" into r; 0 on success */
static int parse_line(const char *line, double *r) {
    const char *p = line;
    char *end;
    for (int i = 0; i < 7; i++) {
        r[i] = strtod(p, &end);
        if (end == p || (i < 6 && *end != ',')) return -1;
        p = end + 1;
    }
    return 0;
}

/* text: like binary, answer every complete line read before blocking on the next read, with one
 * write (the simplest correct program is fgets + printf with setvbuf(stdout, NULL, _IOLBF, 0): one
 * write per answer, slower) */
static int run_text(void) {
    enum { CAP = 1 << 16 };
    static char in[CAP + 1], out[CAP / 8 * 128];
    size_t have = 0;
    for (;;) {
        ssize_t r = read(0, in + have, CAP - have);
        if (r < 0) {
            if (errno == EINTR) continue;
            perror("cf: read");
            return 1;
        }
        if (r == 0) break;
        have += (size_t)r;
        size_t start = 0, used = 0;
        for (size_t i = 0; i < have; i++) {
            if (in[i] != '\n') continue;
            in[i] = '\0';
            double rec[7];
            if (parse_line(in + start, rec) != 0) {
                fprintf(stderr, "cf: bad input line: %s\n", in + start);
                return 1;
            }
            quat q = sample(rec);
            used += (size_t)snprintf(out + used, 128, "%.17g,%.17g,%.17g,%.17g\n", q.w, q.x, q.y, q.z);
            start = i + 1;
            if (used + 128 > sizeof out) {
                if (write_all(out, used) != 0) return 1;
                used = 0;
            }
        }
        if (write_all(out, used) != 0) {
            perror("cf: write");
            return 1;
        }
        memmove(in, in + start, have - start);
        have -= start;
        if (have == CAP) {
            fprintf(stderr, "cf: input line longer than %d bytes\n", CAP);
            return 1;
        }
    }
    if (have != 0) {
        fprintf(stderr, "cf: input ended inside a line\n");
        return 1;
    }
    return 0;
}

int main(int argc, char **argv) {
    const char *proto = getenv("TESTBENCH_PROTOCOL");
    int binary = proto != NULL && strcmp(proto, "binary") == 0;
    KP = 0.707 * 2.35;
    KI = -1.0;
    GRAVITY = 9.80665;
    MAX_DT = 1.0;
    H = 0.3;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--binary") == 0) binary = 1;
        else if (strcmp(argv[i], "--text") == 0) binary = 0;
        else if (i + 1 < argc && strcmp(argv[i], "--kp") == 0) KP = strtod(argv[++i], NULL);
        else if (i + 1 < argc && strcmp(argv[i], "--ki") == 0) KI = strtod(argv[++i], NULL);
        else if (i + 1 < argc && strcmp(argv[i], "--gravity") == 0) GRAVITY = strtod(argv[++i], NULL);
        else if (i + 1 < argc && strcmp(argv[i], "--max-dt") == 0) MAX_DT = strtod(argv[++i], NULL);
        else if (i + 1 < argc && strcmp(argv[i], "--h") == 0) H = strtod(argv[++i], NULL);
        else {
            fprintf(stderr, "cf: unknown argument %s\n", argv[i]);
            return 2;
        }
    }
    if (KI < 0.0) KI = (KP / 2.0) * (KP / 2.0);
    MIN_ACCEL = 0.1 * GRAVITY;
    return binary ? run_binary() : run_text();
}
