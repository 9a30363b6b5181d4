/* A learning Ethernet switch in user space that holds every frame for a fixed delay: the
 * `tc qdisc ... netem delay` of experiments/scaling_network.py where the kernel has no netem
 * (sch_netem not built, no modules to load). One TAP device per network namespace, no vnet
 * header, so the kernel hands over whole, checksummed frames (no offloads to undo).
 *
 *   delay_switch DELAY_US NETNS_PATH...    (e.g. /proc/PID/ns/net)
 *
 * Makes a TAP "es0" in each namespace (IFF_TAP | IFF_NO_PI), prints "ready" on stdout, then
 * forwards: a frame from port i is sent to the port its destination MAC was learnt on, or to
 * every other port (broadcast, unknown), once DELAY_US microseconds have passed since it was
 * read. A line "delay US" on stdin changes the delay; "cut P" drops, silently, every frame to or
 * from port P (the P-th namespace, from 0: a partition, as iptables DROP, no RST) until "heal P";
 * EOF on stdin ends the switch. Frames are
 * held in arrival order (one delay for all: FIFO), at most QUEUE of them (netem's limit is
 * 1,000), the rest dropped and counted on stderr at exit. */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <linux/if.h>
#include <linux/if_tun.h>
#include <poll.h>
#include <sched.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/prctl.h>
#include <time.h>
#include <unistd.h>

#define MAX_PORTS 64
#define QUEUE 8192
#define FRAME 65600
#define MACS 1024

typedef struct { int64_t due_ns; int port; int len; unsigned char *data; } Held;

static Held queue[QUEUE];
static int head = 0, count = 0;
static unsigned char macs[MACS][6];
static int mac_port[MACS], n_macs = 0;

static int64_t now_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (int64_t)t.tv_sec * 1000000000LL + t.tv_nsec;
}

static int open_tap(const char *netns, int home) {
    int ns = open(netns, O_RDONLY);
    if (ns < 0 || setns(ns, CLONE_NEWNET) < 0) { perror(netns); exit(2); }
    int fd = open("/dev/net/tun", O_RDWR | O_NONBLOCK);
    if (fd < 0) { perror("/dev/net/tun"); exit(2); }
    struct ifreq ifr;
    memset(&ifr, 0, sizeof ifr);
    ifr.ifr_flags = IFF_TAP | IFF_NO_PI;
    strncpy(ifr.ifr_name, "es0", IFNAMSIZ - 1);
    if (ioctl(fd, TUNSETIFF, &ifr) < 0) { perror("TUNSETIFF"); exit(2); }
    if (setns(home, CLONE_NEWNET) < 0) { perror("setns home"); exit(2); }
    close(ns);
    return fd;
}

static void learn(const unsigned char *src, int port) {
    if (src[0] & 1) return;  /* a group address is never a source */
    for (int i = 0; i < n_macs; i++)
        if (!memcmp(macs[i], src, 6)) { mac_port[i] = port; return; }
    if (n_macs < MACS) { memcpy(macs[n_macs], src, 6); mac_port[n_macs++] = port; }
}

static int port_of(const unsigned char *dst) {
    if (dst[0] & 1) return -1;
    for (int i = 0; i < n_macs; i++)
        if (!memcmp(macs[i], dst, 6)) return mac_port[i];
    return -1;
}

int main(int argc, char **argv) {
    if (argc < 3) { fprintf(stderr, "usage: %s DELAY_US NETNS_PATH...\n", argv[0]); return 2; }
    int64_t delay_ns = (int64_t)(atof(argv[1]) * 1000.0);
    int ports = argc - 2;
    if (ports > MAX_PORTS) { fprintf(stderr, "at most %d namespaces\n", MAX_PORTS); return 2; }
    prctl(PR_SET_TIMERSLACK, 1UL);  /* wake when the frame is due, not 50 us later */
    int home = open("/proc/self/ns/net", O_RDONLY);
    struct pollfd fds[MAX_PORTS + 1];
    for (int i = 0; i < ports; i++) { fds[i].fd = open_tap(argv[i + 2], home); fds[i].events = POLLIN; }
    fds[ports].fd = 0;
    fds[ports].events = POLLIN;
    for (int i = 0; i < QUEUE; i++) queue[i].data = malloc(FRAME);
    printf("ready\n");
    fflush(stdout);
    long long forwarded = 0, dropped = 0, partitioned = 0;
    int cut[MAX_PORTS] = {0};
    static unsigned char scratch[FRAME];
    char line[128];
    size_t line_len = 0;
    for (;;) {
        int64_t now = now_ns();
        while (count && queue[head].due_ns <= now) {  /* send what is due */
            Held *h = &queue[head];
            int out = port_of(h->data);
            for (int p = 0; p < ports; p++)
                if (p != h->port && (out < 0 || p == out) && !cut[p])
                    if (write(fds[p].fd, h->data, h->len) < 0 && errno != EAGAIN) dropped++;
            forwarded++;
            head = (head + 1) % QUEUE;
            count--;
        }
        struct timespec wait, *timeout = NULL;
        if (count) {
            int64_t left = queue[head].due_ns - now_ns();
            if (left < 0) left = 0;
            wait.tv_sec = left / 1000000000LL;
            wait.tv_nsec = left % 1000000000LL;
            timeout = &wait;
        }
        if (ppoll(fds, ports + 1, timeout, NULL) < 0 && errno != EINTR) { perror("ppoll"); return 2; }
        for (int p = 0; p < ports; p++) {
            if (!(fds[p].revents & POLLIN)) continue;
            for (;;) {  /* drain the port */
                unsigned char *buf = count < QUEUE ? queue[(head + count) % QUEUE].data : scratch;
                ssize_t n = read(fds[p].fd, buf, FRAME);
                if (n <= 0) break;
                if (n < 14) continue;
                if (cut[p]) { partitioned++; continue; }
                learn(buf + 6, p);
                if (count == QUEUE) { dropped++; continue; }
                Held *h = &queue[(head + count) % QUEUE];
                h->due_ns = now_ns() + delay_ns;
                h->port = p;
                h->len = (int)n;
                count++;
            }
        }
        if (fds[ports].revents & (POLLIN | POLLHUP)) {
            ssize_t n = read(0, line + line_len, sizeof line - 1 - line_len);
            if (n <= 0) break;
            line_len += (size_t)n;
            line[line_len] = 0;
            char *nl;
            while ((nl = strchr(line, '\n'))) {
                *nl = 0;
                double us;
                int port;
                if (sscanf(line, "delay %lf", &us) == 1) {
                    delay_ns = (int64_t)(us * 1000.0);
                    printf("delay %.1f\n", us);
                    fflush(stdout);
                } else if (sscanf(line, "cut %d", &port) == 1 && port >= 0 && port < ports) {
                    cut[port] = 1;
                    printf("cut %d\n", port);
                    fflush(stdout);
                } else if (sscanf(line, "heal %d", &port) == 1 && port >= 0 && port < ports) {
                    cut[port] = 0;
                    printf("heal %d\n", port);
                    fflush(stdout);
                }
                memmove(line, nl + 1, strlen(nl + 1) + 1);
                line_len = strlen(line);
            }
        }
    }
    fprintf(stderr, "forwarded %lld frames, dropped %lld, partitioned %lld\n", forwarded, dropped,
            partitioned);
    return 0;
}
