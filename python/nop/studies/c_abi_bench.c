/* `nop bench`'s C caller (nop.studies.c_abi_ref): the ticks of nop.studies.bench.compensator_overhead
 * run through nop's C ABI. The plant is the bundled xArm6 (nop_robot_rk4_step), its input the
 * command of D earlier (before t = 0 the holding input); the measurement ticks and their noise come
 * from the schedule file, so that the C caller and the Python caller see the same ticks. Each tick's
 * nop_compensator_measure (when a measurement arrives) + nop_compensator_command is timed with
 * clock_gettime(CLOCK_MONOTONIC) around the two calls only.
 *
 * usage: c_abi_bench SCHEDULE OUT
 *   SCHEDULE: line 1 the config JSON; line 2 "steps samples"; then per sample "k e_0 ... e_{2nv-1}"
 *             (the noise added to the state, %.17g).
 *   OUT: binary, per tick one int64 (ns) and then per tick nv doubles (the commands). */
#define _POSIX_C_SOURCE 199309L /* clock_gettime */
#include <nop.h>

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static void check(NopStatus s, const char *what) {
    if (s != NOP_STATUS_OK) {
        fprintf(stderr, "%s: %s\n", what, nop_last_error_message());
        exit(1);
    }
}

static int64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: %s SCHEDULE OUT\n", argv[0]);
        return 2;
    }
    FILE *in = fopen(argv[1], "r");
    if (!in) {
        fprintf(stderr, "cannot read %s\n", argv[1]);
        return 1;
    }
    static char json[65536];
    if (!fgets(json, sizeof json, in)) return 1;
    long steps = 0, samples = 0;
    if (fscanf(in, "%ld %ld", &steps, &samples) != 2 || steps <= 0 || samples < 0) return 1;

    NopRobot robot = {0};
    NopConfig config = {0};
    NopCompensator comp = {0};
    check(nop_robot_xarm6(&robot), "nop_robot_xarm6");
    check(nop_config_from_json(json, strlen(json), &config), "nop_config_from_json");
    check(nop_compensator_new(robot, config, "numerical", NULL, NULL, NOP_GUARD_DEFAULT, NULL, &comp), "nop_compensator_new");
    size_t nv = 0;
    double dt = 0, delay = 0;
    check(nop_robot_nv(robot, &nv), "nop_robot_nv");
    check(nop_config_dt(config, &dt), "nop_config_dt");
    check(nop_config_delay(config, &delay), "nop_config_delay");
    long d = (long)(delay / dt + 0.5);

    long *sample_tick = calloc((size_t)samples + 1, sizeof(long));
    double *noise = calloc(((size_t)samples + 1) * 2 * nv, sizeof(double));
    for (long s = 0; s < samples; ++s) {
        if (fscanf(in, "%ld", &sample_tick[s]) != 1) return 1;
        for (size_t i = 0; i < 2 * nv; ++i)
            if (fscanf(in, "%lf", &noise[s * 2 * nv + i]) != 1) return 1;
    }
    fclose(in);
    sample_tick[samples] = -1;

    double *x = calloc(2 * nv, sizeof(double)), *meas = calloc(2 * nv, sizeof(double)), *hold = calloc(nv, sizeof(double));
    double *sent = calloc((size_t)steps * nv, sizeof(double));
    int64_t *ticks = calloc((size_t)steps, sizeof(int64_t));
    check(nop_compensator_holding_input(comp, x, 2 * nv, hold, nv), "nop_compensator_holding_input");
    long next = 0;
    for (long k = 0; k < steps; ++k) {
        double t = (double)k * dt;
        int sample = sample_tick[next] == k;
        if (sample)
            for (size_t i = 0; i < 2 * nv; ++i) meas[i] = x[i] + noise[next * 2 * nv + i];
        int64_t start = now_ns();
        if (sample) check(nop_compensator_measure(comp, t, meas, 2 * nv, NULL), "nop_compensator_measure");
        check(nop_compensator_command(comp, t, sent + k * nv, nv), "nop_compensator_command");
        ticks[k] = now_ns() - start;
        if (sample) next += 1;
        check(nop_robot_rk4_step(robot, x, 2 * nv, k >= d ? sent + (k - d) * nv : hold, nv, dt), "nop_robot_rk4_step");
    }
    FILE *out = fopen(argv[2], "wb");
    if (!out || fwrite(ticks, sizeof(int64_t), (size_t)steps, out) != (size_t)steps ||
        fwrite(sent, sizeof(double), (size_t)steps * nv, out) != (size_t)steps * nv || fclose(out) != 0) {
        fprintf(stderr, "cannot write %s\n", argv[2]);
        return 1;
    }
    check(nop_compensator_free(comp), "nop_compensator_free");
    check(nop_config_free(config), "nop_config_free");
    check(nop_robot_free(robot), "nop_robot_free");
    return 0;
}
