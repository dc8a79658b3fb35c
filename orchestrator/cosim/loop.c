/* The master loop's inner steps (orchestrator/cosim/algorithm.py holds the algorithm's description and
 * builds the tables this file walks; this file is the only home of the per-step loop).
 *
 * lct_cosim_run() steps the schedule's phases through the FMUs' FMI function pointers: it reads the
 * sources (or a fed group's source rows), records the sources' and sinks' outputs into the block
 * buffer, sets the sinks' inputs from the scratch row and steps the components due. It returns to
 * Python (an event code) when the block of recorded rows is full, a feed block is full or used up, at
 * the stop-check points, at the end and on the first non-OK status (the failing operation, call and
 * status are left in the context). The state lives in the context, so a call resumes where the last
 * one returned. Called through ctypes.PyDLL: the GIL stays held, as the Python FMUs' binary expects.
 *
 * Built by `lctsim build` (orchestrator/cosim/native_loop.py) with the system's C compiler. */
#include <stdint.h>
#include <stddef.h>
#include <string.h>
#include <time.h>

typedef int (*io_fn)(void *, const void *, size_t, void *);
typedef int (*step_fn)(void *, double, double, int);

typedef struct {            /* a source read at a read point */
    void *comp;
    io_fn get_real, get_int;
    const uint32_t *rvr;
    int64_t nr;
    double *rbuf;
    const uint32_t *ivr;
    int64_t ni;
    int32_t *ibuf;
    int64_t crumb, slot;
} src_op;

typedef struct {            /* a sink's outputs into the recorded row */
    void *comp;
    io_fn get_real;
    const uint32_t *vr;
    int64_t n, col, crumb, slot;
} rec_op;

typedef struct {            /* a sink's inputs from the scratch row */
    void *comp;
    io_fn set_real, set_int;
    const int64_t *gather;  /* NULL: rvals is a slice of the scratch row itself */
    int64_t nr;
    const uint32_t *rvr;
    double *rvals;
    const int64_t *igather;
    int64_t ni;
    const uint32_t *ivr;
    int32_t *ivals;
    int32_t *int_sent;      /* the integer scratch row when its integers were last set */
    int64_t sent_any, crumb, slot;
} set_op;

typedef struct {
    void *comp;
    step_fn do_step;
    double h;
    int64_t crumb, slot;
} step_op;

typedef struct {
    int64_t read, record, nset, nstep;
    const int64_t *sets, *steps;
} phase;

typedef struct {
    int64_t n_base, hyper, base, t0_ticks, check_every, fed, feeding, head;
    double tick_s;
    int64_t n_real_src, n_int_src;
    double *scratch;
    int32_t *iscratch;
    double *block;
    int64_t row_len, rows_per_block;
    double *feed;
    int64_t feed_rows, feed_len;
    const double *fin;
    int64_t fin_n, fin_pos;
    src_op *srcs;
    int64_t nsrc;
    rec_op *recs;
    int64_t nrec;
    set_op *sets;
    step_op *steps;
    phase *phases;
    int64_t *crumb;
    int64_t *step_ns, *io_ns, *n_steps;
    /* state */
    int64_t k, stage, brow, frow, rows_done;
    /* the failure: operation kind (a CALL code), its index, the FMU's status, the time */
    int64_t fail_call, fail_op, fail_status;
    double fail_t;
} ctx;

enum { EV_DONE = 0, EV_BLOCK_FULL = 1, EV_FEED_FULL = 2, EV_FEED_NEED = 3, EV_CHECK = 4, EV_FAIL = 5 };
/* the CALLS indices of algorithm.py */
enum { C_GET_REAL = 3, C_GET_INT = 4, C_SET_REAL = 5, C_SET_INT = 6, C_DO_STEP = 7 };
enum { S_READ = 0, S_RECORD = 1, S_SET = 2, S_STEP = 3, S_DONE = 4 };

static inline int64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

static int fail(ctx *x, int64_t call, int64_t op, int st, double t)
{
    x->fail_call = call;
    x->fail_op = op;
    x->fail_status = st;
    x->fail_t = t;
    return EV_FAIL;
}

__attribute__((visibility("default"))) int lct_cosim_run(ctx *x)
{
    for (;;) {
        const int64_t k = x->k;
        const phase *ph = &x->phases[k % x->hyper];
        const double t = (double)(x->t0_ticks + k * x->base) * x->tick_s;
        const int last = k == x->n_base;
        int st;
        switch (x->stage) {
        case S_READ:
            x->crumb[1] = k;
            if (ph->read || last) {
                if (x->fed) {
                    if (x->fin_pos == x->fin_n)
                        return EV_FEED_NEED;     /* Python hands the next block (or stops) */
                    const double *f = x->fin + x->fin_pos * (x->n_real_src + x->n_int_src);
                    for (int64_t j = 0; j < x->n_real_src; j++)
                        x->scratch[j] = f[j];
                    for (int64_t j = 0; j < x->n_int_src; j++)
                        x->iscratch[j] = (int32_t)f[x->n_real_src + j];
                    x->fin_pos++;
                } else {
                    for (int64_t s = 0; s < x->nsrc; s++) {
                        src_op *o = &x->srcs[s];
                        int64_t a = now_ns();
                        if (o->nr) {
                            x->crumb[0] = o->crumb + C_GET_REAL;
                            st = o->get_real(o->comp, o->rvr, (size_t)o->nr, o->rbuf);
                            if (st)
                                return fail(x, C_GET_REAL, s, st, t);
                        }
                        if (o->ni) {
                            x->crumb[0] = o->crumb + C_GET_INT;
                            st = o->get_int(o->comp, o->ivr, (size_t)o->ni, o->ibuf);
                            if (st)
                                return fail(x, C_GET_INT, s, st, t);
                        }
                        x->io_ns[o->slot] += now_ns() - a;
                    }
                    if (x->feeding) {
                        double *fr = x->feed + x->frow * x->feed_len;
                        for (int64_t j = 0; j < x->n_real_src; j++)
                            fr[j] = x->scratch[j];
                        for (int64_t j = 0; j < x->n_int_src; j++)
                            fr[x->n_real_src + j] = (double)x->iscratch[j];
                        if (++x->frow == x->feed_rows) {
                            x->frow = 0;
                            x->stage = S_RECORD;
                            return EV_FEED_FULL;     /* Python sends the whole feed block */
                        }
                    }
                }
            }
            /* fall through */
        case S_RECORD:
            if (ph->record || last) {
                double *r = x->block + x->brow * x->row_len;
                if (x->head) {
                    r[0] = t;
                    for (int64_t j = 0; j < x->n_real_src; j++)
                        r[1 + j] = x->scratch[j];
                    for (int64_t j = 0; j < x->n_int_src; j++)
                        r[1 + x->n_real_src + j] = (double)x->iscratch[j];
                }
                for (int64_t s = 0; s < x->nrec; s++) {
                    rec_op *o = &x->recs[s];
                    int64_t a = now_ns();
                    x->crumb[0] = o->crumb;
                    st = o->get_real(o->comp, o->vr, (size_t)o->n, r + o->col);
                    x->io_ns[o->slot] += now_ns() - a;
                    if (st)
                        return fail(x, C_GET_REAL, -1 - s, st, t);
                }
                x->brow++;
                x->rows_done++;
                if (x->brow == x->rows_per_block) {
                    x->brow = 0;
                    x->stage = last ? S_DONE : S_SET;
                    return EV_BLOCK_FULL;            /* Python sends the whole block */
                }
                if (last) {
                    x->stage = S_DONE;
                    return EV_DONE;
                }
            }
            /* fall through */
        case S_SET:
            for (int64_t s = 0; s < ph->nset; s++) {
                const int64_t j = ph->sets[s];
                set_op *o = &x->sets[j];
                int64_t a = now_ns();
                if (o->gather)
                    for (int64_t m = 0; m < o->nr; m++)
                        o->rvals[m] = x->scratch[o->gather[m]];
                x->crumb[0] = o->crumb + C_SET_REAL;
                st = o->set_real(o->comp, o->rvr, (size_t)o->nr, o->rvals);
                if (st)
                    return fail(x, C_SET_REAL, j, st, t);
                /* integers are set only when the integer row changed since they were last set */
                if (o->ni && (!o->sent_any ||
                              memcmp(o->int_sent, x->iscratch, (size_t)x->n_int_src * sizeof(int32_t)))) {
                    for (int64_t m = 0; m < o->ni; m++)
                        o->ivals[m] = x->iscratch[o->igather[m]];
                    x->crumb[0] = o->crumb + C_SET_INT;
                    st = o->set_int(o->comp, o->ivr, (size_t)o->ni, o->ivals);
                    if (st)
                        return fail(x, C_SET_INT, j, st, t);
                    memcpy(o->int_sent, x->iscratch, (size_t)x->n_int_src * sizeof(int32_t));
                    o->sent_any = 1;
                }
                x->io_ns[o->slot] += now_ns() - a;
            }
            /* fall through */
        case S_STEP:
            for (int64_t s = 0; s < ph->nstep; s++) {
                const int64_t j = ph->steps[s];
                step_op *o = &x->steps[j];
                int64_t a = now_ns();
                x->crumb[0] = o->crumb;
                st = o->do_step(o->comp, t, o->h, 1);
                x->step_ns[o->slot] += now_ns() - a;
                x->n_steps[o->slot]++;
                if (st)
                    return fail(x, C_DO_STEP, j, st, t);
            }
            x->k = k + 1;
            x->stage = S_READ;
            if (k % x->check_every == 0 && !x->fed)
                return EV_CHECK;                     /* Python polls for a stop request */
            break;
        default:
            return EV_DONE;
        }
    }
}
