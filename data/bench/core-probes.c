// What the two vCPUs of this machine kind do to a two-worker team: the
// one-way latency of a cache line between the cores, a spin barrier's
// cost, the cost of storing to records the other core has read, and each
// core's speed on a loop of dependent multiply-adds when both run at once.
// Thirty-third session, data/bench/dem-timing.txt.
//   gcc -O2 -pthread data/bench/core-probes.c -o /tmp/core-probes && /tmp/core-probes
#define _GNU_SOURCE
#include <pthread.h>
#include <sched.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>
#include <time.h>

static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + t.tv_nsec * 1e-9; }
static void pin(int cpu) { cpu_set_t s; CPU_ZERO(&s); CPU_SET(cpu, &s); pthread_setaffinity_np(pthread_self(), sizeof s, &s); }

// 1. Ping-pong on one line: round trip / 2 is the one-way latency.
#define PINGS 2000000
static _Alignas(64) atomic_long ball;
static void *pong(void *arg) {
  (void)arg; pin(1);
  for (long i = 0; i < PINGS; i++) {
    while (atomic_load_explicit(&ball, memory_order_acquire) != 2 * i + 1) {}
    atomic_store_explicit(&ball, 2 * i + 2, memory_order_release);
  }
  return 0;
}
static void ping_pong(void) {
  pthread_t t; atomic_store(&ball, 0); pthread_create(&t, 0, pong, 0); pin(0);
  double t0 = now();
  for (long i = 0; i < PINGS; i++) {
    atomic_store_explicit(&ball, 2 * i + 1, memory_order_release);
    while (atomic_load_explicit(&ball, memory_order_acquire) != 2 * i + 2) {}
  }
  double ns = (now() - t0) * 1e9 / PINGS; pthread_join(t, 0);
  printf("ping-pong: round trip %.0f ns, one way %.0f ns\n", ns, ns / 2);
}

// 2. A central counter-and-generation barrier (dustcake's SpinBarrier) with no work between.
#define BARRIERS 2000000
static struct { atomic_long arrived, generation; } central;
static void central_wait(void) {
  long g = atomic_load_explicit(&central.generation, memory_order_acquire);
  if (atomic_fetch_add_explicit(&central.arrived, 1, memory_order_acq_rel) + 1 == 2) {
    atomic_store_explicit(&central.arrived, 0, memory_order_relaxed);
    atomic_fetch_add_explicit(&central.generation, 1, memory_order_release);
  } else {
    while (atomic_load_explicit(&central.generation, memory_order_acquire) == g) __builtin_ia32_pause();
  }
}
static void *barrier_loop(void *arg) { pin((int)(long)arg); for (long i = 0; i < BARRIERS; i++) central_wait(); return 0; }
static void barrier(void) {
  pthread_t t; double t0 = now(); pthread_create(&t, 0, barrier_loop, (void *)1L); barrier_loop((void *)0L); pthread_join(t, 0);
  printf("barrier: %.0f ns each\n", (now() - t0) * 1e9 / BARRIERS);
}

// 3. One core writes 300 records of 9 words (the kinematics of a cut's particles), with the other
// core reading them between the writes or not.
#define RECORDS 300
#define ROUNDS 20000
static _Alignas(64) double records[RECORDS * 9];
static _Alignas(128) atomic_long turn_a;
static _Alignas(128) atomic_long turn_b;
static volatile double sink;
static int reader_reads;
static void wait_for(atomic_long *f, long v) { while (atomic_load_explicit(f, memory_order_acquire) < v) __builtin_ia32_pause(); }
static void *reader(void *arg) {
  (void)arg; pin(1);
  for (long it = 1; it <= ROUNDS; it++) {
    wait_for(&turn_a, it); double s = 0;
    if (reader_reads) for (int k = 0; k < RECORDS * 9; k++) s += records[k];
    sink = s; atomic_store_explicit(&turn_b, it, memory_order_release);
  }
  return 0;
}
static void shared_stores(void) {
  for (reader_reads = 0; reader_reads < 2; reader_reads++) {
    atomic_store(&turn_a, 0); atomic_store(&turn_b, 0);
    pthread_t t; pthread_create(&t, 0, reader, 0); pin(0); double total = 0;
    for (long it = 1; it <= ROUNDS; it++) {
      atomic_store_explicit(&turn_a, it, memory_order_release); wait_for(&turn_b, it);
      double t0 = now();
      for (int r = 0; r < RECORDS; r++) for (int w = 0; w < 9; w++) records[r * 9 + w] = (double)(it + w);
      atomic_thread_fence(memory_order_seq_cst);
      total += now() - t0;
    }
    pthread_join(t, 0);
    printf("stores: %d records (%d lines) in %.2f us, the other core %s\n", RECORDS, RECORDS * 9 * 8 / 64,
           total / ROUNDS * 1e6, reader_reads ? "reading them between rounds" : "idle");
  }
}

// 4. Each core's time for the same dependent multiply-add chain, both at once.
static double chain_s[2];
static void *chain(void *arg) {
  int cpu = (int)(long)arg; pin(cpu); double t0 = now(), y = 1.0;
  for (long i = 0; i < 300000000L; i++) y = y * 1.0000001 + 1e-9;
  sink = y; chain_s[cpu] = now() - t0; return 0;
}
static void core_speeds(void) {
  for (int r = 0; r < 8; r++) {
    pthread_t t[2];
    for (long c = 0; c < 2; c++) pthread_create(&t[c], 0, chain, (void *)c);
    for (int c = 0; c < 2; c++) pthread_join(t[c], 0);
    printf("speeds: cpu0 %.3f s, cpu1 %.3f s, ratio %.2f\n", chain_s[0], chain_s[1], chain_s[0] / chain_s[1]);
  }
}

int main(void) { ping_pong(); barrier(); shared_stores(); core_speeds(); return 0; }
