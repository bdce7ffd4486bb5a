/*
 * walker_follow.c -- follow walker jobs from plain C, with libzmq only.
 *
 * Written from docs/protocol.md section 9 alone: the walker service's
 * events socket is a PUB; every message has two parts, [topic, JSON], the
 * topic one of walker.accepted, walker.started, walker.progress,
 * walker.result, walker.failed, walker.status, and equal to the JSON's
 * "type". Every object has "schema_version": 1; job events carry "job_id"
 * and a per-job "seq" that grows by one per event.
 *
 * Build:  cc -O2 -Wall -o walker_follow walker_follow.c -lzmq
 * Run:    ./walker_follow ENDPOINT [JOB_ID [TIMEOUT_S [JOBS_ENDPOINT]]]   (JOB_ID "" = every job)
 *         e.g. ./walker_follow ipc:///run/user/1000/fingermouse/walker-events
 *
 * Prints one line per event: "topic job_id seq" and, for progress, the
 * stage and frames, for a result the output directory, for a failure the
 * error. With JOB_ID, only that job's events, and it exits 0 after the
 * job's walker.result and 1 after its walker.failed. It exits 3 when
 * nothing at all, not even the service's walker.status heartbeat (every
 * second), arrived for TIMEOUT_S seconds (default 10), and 4 when an event
 * of the job goes backwards in seq (it never should).
 *
 * Events are not kept for late subscribers, and a service killed between
 * counting an event and sending it never sends it (protocol section 9.2):
 * a follower that starts after its job ended, or whose job's walker.result
 * was lost that way, would wait for ever. With JOBS_ENDPOINT (the jobs
 * socket, e.g. ipc:///run/user/1000/fingermouse/walker-jobs) it also asks
 * the journal for the job (a "jobs" request) once it is subscribed and then
 * every 2 s without an event of the job; a job the journal holds as done or
 * failed ends it as its event would, printed with "-" for the seq and
 * "(journal)" after the detail. It exits 2 when the journal does not know
 * the job.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <zmq.h>

static double seconds(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* The value of "key" in a flat JSON object, copied into out (strings
 * without their quotes; escapes are kept as they are). 0 if absent. */
static int json_value(const char *json, const char *key, char *out, size_t size)
{
    char pattern[64];
    snprintf(pattern, sizeof pattern, "\"%s\"", key);
    const char *p = json;
    while ((p = strstr(p, pattern)) != NULL) {
        p += strlen(pattern);
        while (*p == ' ') p++;
        if (*p != ':') continue; /* the text was a value, not a key */
        p++;
        while (*p == ' ') p++;
        size_t n = 0;
        if (*p == '"') {
            p++;
            while (*p && *p != '"' && n + 1 < size) {
                if (*p == '\\' && p[1]) out[n++] = *p++;
                if (n + 1 < size) out[n++] = *p++;
            }
        } else {
            while (*p && *p != ',' && *p != '}' && n + 1 < size) out[n++] = *p++;
        }
        out[n] = '\0';
        return 1;
    }
    return 0;
}

/* Receive one whole message part into a NUL-terminated heap string. */
static char *recv_part(void *sock, int *more)
{
    zmq_msg_t msg;
    zmq_msg_init(&msg);
    if (zmq_msg_recv(&msg, sock, 0) < 0) {
        zmq_msg_close(&msg);
        return NULL;
    }
    size_t n = zmq_msg_size(&msg);
    char *text = malloc(n + 1);
    if (text) {
        memcpy(text, zmq_msg_data(&msg), n);
        text[n] = '\0';
    }
    *more = zmq_msg_more(&msg);
    zmq_msg_close(&msg);
    return text;
}

/* Send [topic, json] on a new REQ socket and wait up to timeout_ms for the
 * reply's JSON (heap string), NULL if none came: a fresh socket each time,
 * since a REQ that lost its reply can send nothing more. */
static char *request(void *ctx, const char *endpoint, const char *topic, const char *json,
                     int timeout_ms)
{
    void *req = zmq_socket(ctx, ZMQ_REQ);
    int linger = 0;
    zmq_setsockopt(req, ZMQ_LINGER, &linger, sizeof linger);
    char *reply = NULL;
    if (zmq_connect(req, endpoint) == 0 &&
        zmq_send(req, topic, strlen(topic), ZMQ_SNDMORE) >= 0 &&
        zmq_send(req, json, strlen(json), 0) >= 0) {
        zmq_pollitem_t item = {req, 0, ZMQ_POLLIN, 0};
        if (zmq_poll(&item, 1, timeout_ms) > 0) {
            int more = 0;
            char *head = recv_part(req, &more);
            if (head && more && strcmp(head, "reply") == 0) reply = recv_part(req, &more);
            while (more) free(recv_part(req, &more));
            free(head);
        }
    }
    zmq_close(req);
    return reply;
}

/* The journal's word on the job: 0 done, 1 failed, -1 not ended or no
 * answer, -2 unknown job; prints the end like its event. */
static int journal_end(void *ctx, const char *jobs_endpoint, const char *job)
{
    char query[160];
    snprintf(query, sizeof query,
             "{\"schema_version\":1,\"type\":\"jobs\",\"ids\":[\"%s\"],\"limit\":1}", job);
    char *reply = request(ctx, jobs_endpoint, "jobs", query, 2000);
    if (!reply) return -1; /* the service is down or busy: ask again later */
    char state[32] = "", detail[512] = "";
    int end = -2;
    /* the job's object, after the reply's own "ok" and "error" */
    const char *info = strstr(reply, "\"jobs\"");
    if (info && json_value(info, "state", state, sizeof state)) {
        end = strcmp(state, "done") == 0 ? 0 : strcmp(state, "failed") == 0 ? 1 : -1;
    }
    if (end >= 0) {
        json_value(info, end == 0 ? "out" : "error", detail, sizeof detail);
        printf("%s %s - %s (journal)\n", end == 0 ? "walker.result" : "walker.failed", job,
               detail);
        fflush(stdout);
    }
    free(reply);
    return end;
}

int main(int argc, char **argv)
{
    if (argc < 2) {
        fprintf(stderr, "usage: %s ENDPOINT [JOB_ID [TIMEOUT_S [JOBS_ENDPOINT]]]\n", argv[0]);
        return 2;
    }
    const char *endpoint = argv[1];
    const char *job = argc > 2 && argv[2][0] ? argv[2] : NULL; /* "" = every job */
    int timeout_ms = (argc > 3 ? atoi(argv[3]) : 10) * 1000;
    const char *jobs_endpoint = job && argc > 4 && argv[4][0] ? argv[4] : NULL;

    void *ctx = zmq_ctx_new();
    void *sub = zmq_socket(ctx, ZMQ_SUB);
    int linger = 0;
    zmq_setsockopt(sub, ZMQ_LINGER, &linger, sizeof linger);
    /* prefix subscription: every walker topic, the heartbeat included */
    zmq_setsockopt(sub, ZMQ_SUBSCRIBE, "walker.", strlen("walker."));
    if (zmq_connect(sub, endpoint) != 0) {
        fprintf(stderr, "cannot connect to %s: %s\n", endpoint, zmq_strerror(zmq_errno()));
        return 2;
    }

    long last_seq = 0;
    int status = 3;
    /* the journal is asked once a message shows the subscription is live
     * (an event sent after that cannot be missed), then every 2 s without
     * an event of the job */
    double asked_at = -1.0, heard_at = 0.0;
    int live = 0;
    for (;;) {
        double now = seconds();
        if (jobs_endpoint && live &&
            (asked_at < 0 || (now - asked_at >= 2.0 && now - heard_at >= 2.0))) {
            asked_at = now;
            int end = journal_end(ctx, jobs_endpoint, job);
            if (end == -2) {
                fprintf(stderr, "the journal does not know job %s\n", job);
                status = 2;
                break;
            }
            if (end >= 0) {
                status = end;
                break;
            }
        }
        zmq_pollitem_t item = {sub, 0, ZMQ_POLLIN, 0};
        int ready = zmq_poll(&item, 1, timeout_ms);
        if (ready <= 0) {
            fprintf(stderr, "nothing from the service for %d s\n", timeout_ms / 1000);
            break;
        }
        live = 1;
        int more = 0;
        char *topic = recv_part(sub, &more);
        char *json = more ? recv_part(sub, &more) : NULL;
        while (more) { /* a well-formed event has exactly two parts */
            free(recv_part(sub, &more));
        }
        if (!topic || !json) {
            free(topic);
            free(json);
            continue;
        }
        char version[16] = "", job_id[64] = "", seq[32] = "";
        json_value(json, "schema_version", version, sizeof version);
        if (strcmp(version, "1") != 0) { /* a version this client does not know */
            free(topic);
            free(json);
            continue;
        }
        int is_job_event = json_value(json, "job_id", job_id, sizeof job_id);
        if (strcmp(topic, "walker.status") == 0 || !is_job_event ||
            (job && strcmp(job, job_id) != 0)) {
            free(topic);
            free(json);
            continue;
        }
        json_value(json, "seq", seq, sizeof seq);
        char detail[512] = "";
        if (strcmp(topic, "walker.progress") == 0) {
            char stage[64] = "", done[32] = "", total[32] = "", fraction[32] = "";
            json_value(json, "stage", stage, sizeof stage);
            json_value(json, "frames_done", done, sizeof done);
            json_value(json, "frames_total", total, sizeof total);
            json_value(json, "fraction", fraction, sizeof fraction);
            snprintf(detail, sizeof detail, "%s %s/%s %s", stage, done, total, fraction);
        } else if (strcmp(topic, "walker.result") == 0) {
            json_value(json, "out", detail, sizeof detail);
        } else if (strcmp(topic, "walker.failed") == 0) {
            json_value(json, "error", detail, sizeof detail);
        } else if (strcmp(topic, "walker.started") == 0) {
            json_value(json, "attempt", detail, sizeof detail);
        }
        printf("%s %s %s %s\n", topic, job_id, seq, detail);
        fflush(stdout);
        if (job) {
            heard_at = seconds();
            long s = atol(seq);
            if (s <= last_seq) {
                fprintf(stderr, "seq went from %ld to %ld\n", last_seq, s);
                status = 4;
                free(topic);
                free(json);
                break;
            }
            last_seq = s;
            int end = strcmp(topic, "walker.result") == 0 ? 0
                      : strcmp(topic, "walker.failed") == 0 ? 1
                                                             : -1;
            if (end >= 0) {
                status = end;
                free(topic);
                free(json);
                break;
            }
        }
        free(topic);
        free(json);
    }
    zmq_close(sub);
    zmq_ctx_term(ctx);
    return status;
}
