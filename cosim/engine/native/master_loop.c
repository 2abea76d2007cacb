/* The co-simulation master's stepping loop in C (cosim/engine/loop.py builds and drives it).
 *
 * Python sets everything up (instances, value references, connections, order) and hands over
 * one array of Node structs; this loop then runs communication steps without any Python in
 * between: the data exchange of the chosen algorithm, the row of every output recorded at each
 * communication point, and the steps of every FMU. FMI 2.0 and FMI 3.0 instances may be mixed.
 * On a non-OK status (worse than warning) the loop stops and reports where.
 */
#include <stdbool.h>
#include <stddef.h>

typedef int (*get2_t)(void*, const unsigned*, size_t, double*);
typedef int (*set2_t)(void*, const unsigned*, size_t, const double*);
typedef int (*step2_t)(void*, double, double, int);
typedef int (*get3_t)(void*, const unsigned*, size_t, double*, size_t);
typedef int (*set3_t)(void*, const unsigned*, size_t, const double*, size_t);
typedef int (*step3_t)(void*, double, double, bool, bool*, bool*, bool*, double*);

typedef struct {
    int version;            /* 2 or 3 */
    int feedthrough;        /* an output depends on an input */
    int independent;        /* an output depends on no input */
    void* instance;
    void* get;              /* fmi2GetReal / fmi3GetFloat64 */
    void* set;              /* fmi2SetReal / fmi3SetFloat64 */
    void* step;             /* fmi2DoStep / fmi3DoStep */
    const unsigned* out_vr; size_t n_out; double* out;
    const unsigned* in_vr;  size_t n_in;  double* in;
    const int* src_node;    /* per input: index of the node that drives it */
    const int* src_pos;     /* per input: position in that node's outputs */
} Node;

/* where a run stopped: the node, the function (0 get, 1 set, 2 step), the status, the tick */
typedef struct { int node; int function; int status; long tick; } Failure;

enum { GET = 0, SET = 1, STEP = 2 };

/* reported as the status when an FMI 3.0 FMU asks to terminate the simulation in fmi3DoStep */
#define TERMINATED 100

static int get_outputs(Node* n) {
    if (n->n_out == 0) return 0;
    if (n->version == 3) return ((get3_t)n->get)(n->instance, n->out_vr, n->n_out, n->out, n->n_out);
    return ((get2_t)n->get)(n->instance, n->out_vr, n->n_out, n->out);
}

static int set_inputs(Node* nodes, Node* n) {
    size_t j;
    if (n->n_in == 0) return 0;
    for (j = 0; j < n->n_in; j++) n->in[j] = nodes[n->src_node[j]].out[n->src_pos[j]];
    if (n->version == 3) return ((set3_t)n->set)(n->instance, n->in_vr, n->n_in, n->in, n->n_in);
    return ((set2_t)n->set)(n->instance, n->in_vr, n->n_in, n->in);
}

static int do_step(Node* n, double t, double h) {
    if (n->version == 3) {
        bool event = false, terminate = false, early = false;
        double last = t;
        int status = ((step3_t)n->step)(n->instance, t, h, true, &event, &terminate, &early, &last);
        return (status <= 1 && terminate) ? TERMINATED : status;
    }
    return ((step2_t)n->step)(n->instance, t, h, 1);
}

#define CHECK(expr, which_node, which_function)                                              \
    do {                                                                                     \
        int status_ = (expr);                                                                \
        if (status_ > 1) { fail->node = (which_node); fail->function = (which_function);     \
                           fail->status = status_; return -1; }                              \
    } while (0)

/* The Gauss-Seidel exchange at one communication point: the nodes with outputs that depend on
 * no input first (a node with both kinds is read again later), then the feedthrough nodes in
 * order (inputs, then outputs), then the inputs of the others. `order` lists node indices in
 * dependency order. */
int exchange_gauss_seidel(Node* nodes, const int* order, int n_nodes, Failure* fail) {
    int i;
    for (i = 0; i < n_nodes; i++) {
        Node* n = &nodes[order[i]];
        if (n->independent) CHECK(get_outputs(n), order[i], GET);
    }
    for (i = 0; i < n_nodes; i++) {
        Node* n = &nodes[order[i]];
        if (n->feedthrough) {
            CHECK(set_inputs(nodes, n), order[i], SET);
            CHECK(get_outputs(n), order[i], GET);
        }
    }
    for (i = 0; i < n_nodes; i++) {
        Node* n = &nodes[order[i]];
        if (!n->feedthrough) CHECK(set_inputs(nodes, n), order[i], SET);
    }
    return 0;
}

/* The Jacobi exchange: every output, then every input. */
int exchange_jacobi(Node* nodes, const int* order, int n_nodes, Failure* fail) {
    int i;
    for (i = 0; i < n_nodes; i++) CHECK(get_outputs(&nodes[order[i]]), order[i], GET);
    for (i = 0; i < n_nodes; i++) CHECK(set_inputs(nodes, &nodes[order[i]]), order[i], SET);
    return 0;
}

/* Communication points k0 .. k1 (inclusive) of the grid t_k = t0 + k h. At each: exchange,
 * record the row [t_k, outputs of node order[0], order[1], ...] into rows, and, if k < last,
 * step every node from t_k to t_{k+1}. Returns the number of rows written, or -1 with *fail
 * set (the rows up to and including the failing point are written: fail->tick + 1 - k0).
 * If *stop is non-zero after a point is recorded (a signal handler of the host set it, maybe
 * during an FMU call), the loop returns before stepping: fewer rows than asked for, the last
 * one the point the run stopped at. */
long run_points(Node* nodes, const int* order, int n_nodes, int jacobi, double t0, double h,
                long k0, long k1, long last, double* rows, long row_width, Failure* fail,
                const volatile int* stop) {
    long k;
    int i;
    size_t j;
    for (k = k0; k <= k1; k++) {
        double t = t0 + (double)k * h;
        double* row = rows + (k - k0) * row_width;
        fail->tick = k;
        if ((jacobi ? exchange_jacobi : exchange_gauss_seidel)(nodes, order, n_nodes, fail)) return -1;
        *row++ = t;
        for (i = 0; i < n_nodes; i++) {
            Node* n = &nodes[order[i]];
            for (j = 0; j < n->n_out; j++) *row++ = n->out[j];
        }
        if (k == last) break;
        if (stop && *stop) return k - k0 + 1;
        for (i = 0; i < n_nodes; i++) CHECK(do_step(&nodes[order[i]], t, h), order[i], STEP);
    }
    return k1 - k0 + 1;
}
