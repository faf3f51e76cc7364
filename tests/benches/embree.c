/* Embree 3 on lampa's ray tree: the peer of issue 8's numbers. It reads the file that
 * `cargo bench --bench raytree -- SCENE OUT` writes (the f64 reference tracer's every ray, with
 * the scene's camera-relative triangles and round spheres), builds an Embree scene (triangles;
 * spheres as Embree's exact RTC_GEOMETRY_TYPE_SPHERE_POINT, not tessellated) and traces the same
 * rays in 16-ray packets (rtcIntersect16 for primary and secondary rays, rtcOccluded16 for
 * shadow rays) on every core, printing rays per second (the median of several runs) and how
 * often its hits agree with the reference's. Built only by tests/benches/peers.sh:
 *
 *     cc -O2 -o /tmp/lampa-embree tests/benches/embree.c -lembree3 -lpthread -lm
 *     /tmp/lampa-embree /tmp/bunny.rays
 *
 * Packets take 16 consecutive rays of one kind and depth in the reference's pixel order (row-
 * major), so they are as coherent as a wavefront tracer's queues: primary packets are 16 adjacent
 * pixels of a row. */
#include <embree3/rtcore.h>
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

typedef struct {
    float o[3], d[3], t_max, hit_t;
    uint32_t kind, depth;
} Ray;

static RTCScene scene;
static Ray *rays; /* sorted: closest-hit rays by depth, then shadow rays by depth */
static uint64_t n_rays;
static uint64_t n_packets;
static uint64_t *packet_start; /* n_packets + 1 entries; a packet never mixes kinds */
static volatile uint64_t next_packet;
static uint64_t agree[2], total[2];

static void die(const char *what) {
    fprintf(stderr, "embree: %s\n", what);
    exit(1);
}

static void read_exact(FILE *f, void *p, size_t n, const char *what) {
    if (fread(p, 1, n, f) != n) die(what);
}

static void *worker(void *arg) {
    int check = *(int *)arg;
    uint64_t ok[2] = {0, 0}, all[2] = {0, 0};
    for (;;) {
        uint64_t p = __atomic_fetch_add(&next_packet, 1, __ATOMIC_RELAXED);
        if (p >= n_packets) break;
        uint64_t s = packet_start[p], n = packet_start[p + 1] - s;
        int valid[16];
        struct RTCIntersectContext ctx;
        rtcInitIntersectContext(&ctx);
        ctx.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
        struct RTCRayHit16 rh;
        memset(&rh, 0, sizeof rh);
        for (int i = 0; i < 16; i++) {
            const Ray *r = &rays[s + (i < (int)n ? i : 0)];
            valid[i] = i < (int)n ? -1 : 0;
            rh.ray.org_x[i] = r->o[0]; rh.ray.org_y[i] = r->o[1]; rh.ray.org_z[i] = r->o[2];
            rh.ray.dir_x[i] = r->d[0]; rh.ray.dir_y[i] = r->d[1]; rh.ray.dir_z[i] = r->d[2];
            rh.ray.tnear[i] = 0.0f;
            rh.ray.tfar[i] = r->t_max;
            rh.ray.mask[i] = 0xffffffffu;
            rh.ray.flags[i] = 0;
            rh.ray.time[i] = 0.0f;
            rh.hit.geomID[i] = RTC_INVALID_GEOMETRY_ID;
        }
        int shadow = rays[s].kind == 2;
        if (shadow)
            rtcOccluded16(valid, scene, &ctx, &rh.ray);
        if (!shadow)
            rtcIntersect16(valid, scene, &ctx, &rh);
        if (!check) continue;
        for (int i = 0; i < (int)n; i++) {
            const Ray *r = &rays[s + i];
            int embree_hit = shadow ? rh.ray.tfar[i] == -INFINITY
                                    : rh.hit.geomID[i] != RTC_INVALID_GEOMETRY_ID;
            int reference_hit = r->hit_t >= 0.0f;
            ok[shadow] += embree_hit == reference_hit;
            all[shadow]++;
        }
    }
    if (check) {
        for (int k = 0; k < 2; k++) {
            __atomic_fetch_add(&agree[k], ok[k], __ATOMIC_RELAXED);
            __atomic_fetch_add(&total[k], all[k], __ATOMIC_RELAXED);
        }
    }
    return NULL;
}

static double seconds(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + t.tv_nsec * 1e-9;
}

static double run(int threads, int check) {
    pthread_t tid[64];
    next_packet = 0;
    double t0 = seconds();
    for (int i = 0; i < threads; i++)
        if (pthread_create(&tid[i], NULL, worker, &check)) die("pthread_create");
    for (int i = 0; i < threads; i++) pthread_join(tid[i], NULL);
    return seconds() - t0;
}

static int by_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv) {
    if (argc < 2) {
        fprintf(stderr, "usage: %s FILE.rays [runs]\n", argv[0]);
        return 2;
    }
    int runs = argc > 2 ? atoi(argv[2]) : 7;
    if (runs < 1 || runs > 1000) runs = 7;
    FILE *f = fopen(argv[1], "rb");
    if (!f) die(argv[1]);
    char magic[4];
    uint32_t nv, nt, ns;
    read_exact(f, magic, 4, "magic");
    if (memcmp(magic, "LRT1", 4)) die("not a lampa ray tree (LRT1)");
    read_exact(f, &nv, 4, "header");
    read_exact(f, &nt, 4, "header");
    read_exact(f, &ns, 4, "header");
    read_exact(f, &n_rays, 8, "header");

    RTCDevice device = rtcNewDevice(NULL);
    if (!device) die("rtcNewDevice");
    scene = rtcNewScene(device);
    rtcSetSceneBuildQuality(scene, RTC_BUILD_QUALITY_HIGH);
    if (nt > 0) {
        RTCGeometry g = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_TRIANGLE);
        float *v = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                           3 * sizeof(float), nv);
        read_exact(f, v, (size_t)nv * 12, "vertices");
        uint32_t *ix = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                               3 * sizeof(uint32_t), nt);
        read_exact(f, ix, (size_t)nt * 12, "triangles");
        rtcCommitGeometry(g);
        rtcAttachGeometry(scene, g);
        rtcReleaseGeometry(g);
    } else {
        float skip[3];
        for (uint32_t i = 0; i < nv; i++) read_exact(f, skip, 12, "vertices");
    }
    if (ns > 0) {
        RTCGeometry g = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_SPHERE_POINT);
        float *v = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT4,
                                           4 * sizeof(float), ns);
        read_exact(f, v, (size_t)ns * 16, "spheres");
        rtcCommitGeometry(g);
        rtcAttachGeometry(scene, g);
        rtcReleaseGeometry(g);
    }
    double tb = seconds();
    rtcCommitScene(scene);
    double build_ms = (seconds() - tb) * 1e3;

    rays = malloc(n_rays * sizeof(Ray));
    if (!rays) die("out of memory");
    read_exact(f, rays, n_rays * sizeof(Ray), "rays");
    fclose(f);
    /* A stable counting sort into (closest or shadow, depth) buckets keeps pixel order within
     * each. */
    {
        uint32_t max_depth = 0;
        for (uint64_t i = 0; i < n_rays; i++)
            if (rays[i].depth > max_depth) max_depth = rays[i].depth;
        uint64_t buckets = 2 * (uint64_t)(max_depth + 1);
        uint64_t *count = calloc(buckets + 1, sizeof(uint64_t));
        Ray *sorted = malloc(n_rays * sizeof(Ray));
        if (!count || !sorted) die("out of memory");
        for (uint64_t i = 0; i < n_rays; i++)
            count[(rays[i].kind == 2) * (max_depth + 1) + rays[i].depth + 1]++;
        for (uint64_t b = 0; b < buckets; b++) count[b + 1] += count[b];
        uint64_t *bucket_start = malloc((buckets + 1) * sizeof(uint64_t));
        memcpy(bucket_start, count, (buckets + 1) * sizeof(uint64_t));
        for (uint64_t i = 0; i < n_rays; i++)
            sorted[count[(rays[i].kind == 2) * (max_depth + 1) + rays[i].depth]++] = rays[i];
        free(rays);
        rays = sorted;
        packet_start = malloc((n_rays / 16 + buckets + 2) * sizeof(uint64_t));
        n_packets = 0;
        for (uint64_t b = 0; b < buckets; b++)
            for (uint64_t s = bucket_start[b]; s < bucket_start[b + 1]; s += 16)
                packet_start[n_packets++] = s;
        packet_start[n_packets] = n_rays;
        free(count);
        free(bucket_start);
    }

    int threads = (int)sysconf(_SC_NPROCESSORS_ONLN);
    if (threads < 1) threads = 1;
    if (threads > 64) threads = 64;
    run(threads, 1); /* warm-up, and the agreement check */
    double *t = malloc(runs * sizeof(double));
    for (int i = 0; i < runs; i++) t[i] = run(threads, 0);
    qsort(t, runs, sizeof(double), by_double);
    double median = t[runs / 2];
    printf("embree %s: %u triangles, %u spheres, build %.1f ms, %llu rays on %d threads, "
           "median of %d: %.4f s, %.2f Mrays/s (best %.2f); hits agree with the reference: "
           "closest %.4f%%, shadow %.4f%%\n",
           argv[1], nt, ns, build_ms, (unsigned long long)n_rays, threads, runs, median,
           n_rays / median * 1e-6, n_rays / t[0] * 1e-6,
           total[0] ? 100.0 * agree[0] / total[0] : 100.0,
           total[1] ? 100.0 * agree[1] / total[1] : 100.0);
    rtcReleaseScene(scene);
    rtcReleaseDevice(device);
    return 0;
}
