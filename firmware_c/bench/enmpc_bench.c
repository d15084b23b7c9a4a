/**
 * @file enmpc_bench.c
 * @brief Native timing of enmpc_law_evaluate() over a set of parameter points.
 *
 * Usage: enmpc_bench POINTS_FILE [PASSES [GAP_MS]]
 *        enmpc_bench --random N SEED [PASSES [GAP_MS]]
 *
 * POINTS_FILE holds one point per line, four numbers (x_p = e, alpha_R, v, delta).
 * --random draws N points uniformly from the full box widened by 10 % per side
 * (so some are clamped) with a fixed-seed generator.
 *
 * Each pass visits every point once, in order, chunk by chunk (BENCH_CHUNK points),
 * and times that single call with CLOCK_MONOTONIC; the cost of an empty timer pair
 * (its minimum) is subtracted, after one untimed visit of the chunk (the caches then
 * hold what the chunk's calls read). The passes are GAP_MS apart (default 0). A
 * point's time is its minimum over the passes: that removes preemption by other
 * processes and, with the passes spread over seconds, the bursts in which other guests
 * of a shared host slow every call for a while (the branch history still differs from
 * call to call because the other points run in between). A chunk's points and results
 * take less than a core's L2 cache, so the bench's own arrays do not push the tables
 * out of it between two calls (on a long point list they would, and every figure would
 * carry misses the evaluator does not cause): the figures are those of a controller
 * whose tables stay cached, as in a loop. The cold case is measured apart: for the
 * first BENCH_COLD_N points, BENCH_EVICT_BYTES of memory is written before the call,
 * so the tables come from beyond the cache the buffer displaced.
 * Prints one JSON object:
 *   n, passes, gap_ms, timer_overhead_ns, p50_ns, p99_ns, max_ns, mean_ns, loop_ns
 *   (tight loop over all points, per call), ops_at_max, index_at_max (the slowest
 *   point's line, from 0), ops_worst,
 *   ns_per_op, worst_bound_ns, cold_n, cold_p50_ns, cold_p90_ns (single calls, so
 *   preemption is not filtered out of these two), and the op counts seen.
 * An "op" is one unit of variable work: a tree node visited or a half-plane
 * evaluated (everything else -- input checks, clamping, the affine law, layer 3
 * -- is the same for every point). ops_worst = ENMPC_DEPTH_MAX + ENMPC_ROWS_WORST
 * is the generator's worst-case operation count. ns_per_op is the least-squares
 * slope of the point times over their op counts. The bound starts from the
 * slowest point measured (which carries the fixed cost and the worst cache and
 * branch behaviour seen) and charges the ops it did not do at that rate:
 *   worst_bound_ns = max_ns + max(0, ops_worst - ops_at_max) * max(0, ns_per_op).
 */
#include <errno.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "enmpc.h"

#define BENCH_N_MAX (1000000u)
#define BENCH_PASSES_MAX (100u)
#define BENCH_GAP_MS_MAX (10000u)
#define BENCH_CHUNK (8192u)              /* 8192 points: 256 KiB of x, 96 KiB of results */
#define BENCH_COLD_N (128u)
#define BENCH_EVICT_BYTES (16u << 20u) /* beyond the L2 of current cores */

static double bench_x[BENCH_N_MAX][ENMPC_N_PARAMS];
static double bench_t[BENCH_N_MAX];
static double bench_sorted[BENCH_N_MAX];
static uint32_t bench_ops[BENCH_N_MAX];
static double bench_cold[BENCH_COLD_N];
static volatile uint8_t bench_evict[BENCH_EVICT_BYTES];

static double bench_now_ns(void)
{
    struct timespec ts;
    (void)clock_gettime(CLOCK_MONOTONIC, &ts);
    return ((double)ts.tv_sec * 1.0e9) + (double)ts.tv_nsec;
}

/** xorshift64*: a fixed-seed generator, the same on every machine. */
static uint64_t bench_state = 0x9E3779B97F4A7C15u;

static double bench_uniform(void)
{
    bench_state ^= bench_state >> 12u;
    bench_state ^= bench_state << 25u;
    bench_state ^= bench_state >> 27u;
    return (double)((bench_state * 2685821657736338717u) >> 11u) * (1.0 / 9007199254740992.0);
}

static int bench_cmp(const void *a_p, const void *b_p)
{
    const double a = *(const double *)a_p;
    const double b = *(const double *)b_p;
    return (a < b) ? -1 : ((a > b) ? 1 : 0);
}

static uint32_t bench_read(const char *path)
{
    uint32_t n = 0u;
    FILE *f_p = fopen(path, "r");

    if (f_p == NULL) {
        (void)fprintf(stderr, "enmpc_bench: cannot open %s: %s\n", path, strerror(errno));
        exit(2);
    } else {
        while (n < BENCH_N_MAX) {
            double *x = bench_x[n];
            if (fscanf(f_p, "%lf %lf %lf %lf", &x[0], &x[1], &x[2], &x[3]) != 4) {
                break;
            } else {
                n++;
            }
        }
        (void)fclose(f_p);
    }
    return n;
}

static uint32_t bench_random(uint32_t n, uint64_t seed)
{
    uint32_t i;
    uint32_t j;

    bench_state = (seed == 0u) ? 0x9E3779B97F4A7C15u : seed;
    for (i = 0u; i < n; i++) {
        for (j = 0u; j < ENMPC_N_PARAMS; j++) {
            const double w = enmpc_box_hi[j] - enmpc_box_lo[j];
            bench_x[i][j] = enmpc_box_lo[j] - (0.1 * w) + (1.2 * w * bench_uniform());
        }
    }
    return n;
}

int main(int argc, char **argv)
{
    static const double u_prev[ENMPC_N_OUTPUTS] = {0.0, 0.0, 0.0, 0.0};
    enmpc_eval_t res;
    uint32_t n;
    uint32_t passes = 5u;
    uint32_t gap_ms = 0u;
    int opt;
    uint32_t i;
    uint32_t pass;
    uint32_t chunk;
    uint32_t cold_n;
    uint32_t ops_min = UINT32_MAX;
    uint32_t ops_max = 0u;
    double overhead = 1.0e30;
    double sum = 0.0;
    double sx = 0.0;
    double sy = 0.0;
    double sxx = 0.0;
    double sxy = 0.0;
    double slope = 0.0;
    double t_max = -1.0;
    uint32_t ops_at_max = 0u;
    uint32_t index_at_max = 0u;
    double sink = 0.0;
    double t0;
    double loop_ns;
    const uint32_t ops_worst = ENMPC_DEPTH_MAX + ENMPC_ROWS_WORST;

    if ((argc >= 4) && (strcmp(argv[1], "--random") == 0)) {
        const unsigned long req = strtoul(argv[2], NULL, 10);
        n = bench_random((req > BENCH_N_MAX) ? BENCH_N_MAX : (uint32_t)req, strtoull(argv[3], NULL, 10));
        opt = 4;
    } else if (argc >= 2) {
        n = bench_read(argv[1]);
        opt = 2;
    } else {
        (void)fprintf(stderr, "usage: enmpc_bench POINTS_FILE [PASSES [GAP_MS]] | --random N SEED [PASSES [GAP_MS]]\n");
        return 2;
    }
    if (argc > opt) {
        passes = (uint32_t)strtoul(argv[opt], NULL, 10);
    } else {
        /* default */
    }
    if (argc > (opt + 1)) {
        gap_ms = (uint32_t)strtoul(argv[opt + 1], NULL, 10);
    } else {
        /* default */
    }
    if ((n == 0u) || (passes == 0u) || (passes > BENCH_PASSES_MAX) || (gap_ms > BENCH_GAP_MS_MAX)) {
        (void)fprintf(stderr, "enmpc_bench: need >= 1 point, 1..%u passes, a gap of 0..%u ms\n", BENCH_PASSES_MAX,
                      BENCH_GAP_MS_MAX);
        return 2;
    } else {
        /* arguments fine */
    }

    for (i = 0u; i < 100000u; i++) {
        const double a = bench_now_ns();
        const double b = bench_now_ns();
        overhead = ((b - a) < overhead) ? (b - a) : overhead;
    }
    for (i = 0u; i < n; i++) {
        bench_t[i] = 1.0e30;
    }
    for (pass = 0u; pass < passes; pass++) {
        if (pass > 0u) {
            /* spin, not sleep: a sleeping core comes back slower (clock, caches, predictors) */
            const double until = bench_now_ns() + ((double)gap_ms * 1.0e6);
            while (bench_now_ns() < until) {
                /* wait */
            }
        } else {
            /* the first pass starts at once */
        }
        for (chunk = 0u; chunk < n; chunk += BENCH_CHUNK) {
            const uint32_t end = ((n - chunk) > BENCH_CHUNK) ? (chunk + BENCH_CHUNK) : n;
            for (i = chunk; i < end; i++) { /* untimed: the chunk's tables and points into the caches */
                (void)enmpc_law_evaluate(bench_x[i], u_prev, &res);
                sink += res.u[3];
            }
            for (i = chunk; i < end; i++) {
                const double a = bench_now_ns();
                (void)enmpc_law_evaluate(bench_x[i], u_prev, &res);
                const double b = bench_now_ns();
                const double dt = (b - a) - overhead;
                sink += res.u[0];
                bench_t[i] = (dt < bench_t[i]) ? dt : bench_t[i];
                bench_ops[i] = res.nodes_visited + res.rows_scanned;
            }
        }
    }
    cold_n = BENCH_COLD_N;
    if (n < cold_n) {
        cold_n = n;
    } else {
        /* enough points */
    }
    for (i = 0u; i < cold_n; i++) {
        uint32_t k;
        for (k = 0u; k < BENCH_EVICT_BYTES; k += 64u) {
            bench_evict[k] = (uint8_t)(bench_evict[k] + 1u);
        }
        {
            const double a = bench_now_ns();
            (void)enmpc_law_evaluate(bench_x[i], u_prev, &res);
            const double b = bench_now_ns();
            sink += res.u[2];
            bench_cold[i] = (b - a) - overhead;
        }
    }
    qsort(bench_cold, cold_n, sizeof(bench_cold[0]), bench_cmp);
    t0 = bench_now_ns();
    for (i = 0u; i < n; i++) {
        (void)enmpc_law_evaluate(bench_x[i], u_prev, &res);
        sink += res.u[1];
    }
    loop_ns = (bench_now_ns() - t0) / (double)n;

    for (i = 0u; i < n; i++) {
        const double t = (bench_t[i] > 0.0) ? bench_t[i] : 0.0;
        const double o = (double)bench_ops[i];
        bench_sorted[i] = t;
        sum += t;
        sx += o;
        sy += t;
        sxx += o * o;
        sxy += o * t;
        if (t > t_max) {
            t_max = t;
            ops_at_max = bench_ops[i];
            index_at_max = i;
        } else {
            /* not the slowest */
        }
        ops_min = (bench_ops[i] < ops_min) ? bench_ops[i] : ops_min;
        ops_max = (bench_ops[i] > ops_max) ? bench_ops[i] : ops_max;
    }
    if (((double)n * sxx) - (sx * sx) > 0.0) {
        slope = (((double)n * sxy) - (sx * sy)) / (((double)n * sxx) - (sx * sx));
    } else {
        slope = 0.0; /* every point did the same work: no slope to estimate */
    }
    slope = (slope > 0.0) ? slope : 0.0;
    qsort(bench_sorted, n, sizeof(bench_sorted[0]), bench_cmp);
    (void)printf("{\"n\": %u, \"passes\": %u, \"gap_ms\": %u, \"timer_overhead_ns\": %.2f, \"p50_ns\": %.2f, \"p99_ns\": %.2f, "
                 "\"max_ns\": %.2f, \"mean_ns\": %.2f, \"loop_ns\": %.2f, \"ops_min\": %u, \"ops_max\": %u, "
                 "\"ops_at_max\": %u, \"index_at_max\": %u, \"ops_worst\": %u, \"ns_per_op\": %.3f, \"worst_bound_ns\": %.2f, "
                 "\"cold_n\": %u, \"cold_p50_ns\": %.2f, \"cold_p90_ns\": %.2f, \"law_hash\": \"%s\", \"sink\": %.1f}\n",
                 n, passes, gap_ms, overhead, bench_sorted[n / 2u], bench_sorted[(uint32_t)(0.99 * (double)(n - 1u))],
                 bench_sorted[n - 1u], sum / (double)n, loop_ns, ops_min, ops_max, ops_at_max, index_at_max, ops_worst, slope,
                 t_max + ((ops_worst > ops_at_max) ? ((double)(ops_worst - ops_at_max) * slope) : 0.0),
                 cold_n, bench_cold[cold_n / 2u], bench_cold[(uint32_t)(0.9 * (double)(cold_n - 1u))], enmpc_law_hash(), sink);
    return 0;
}
