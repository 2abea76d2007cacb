/* The test hosts' arguments after STEPS: "VR=VALUE" (a Real set in initialization mode) and
 * "VR" (a Real printed after the steps), at most HOST_ARGS_MAX of each. */
#ifndef AUV_COSIM_TEST_HOST_ARGS_H
#define AUV_COSIM_TEST_HOST_ARGS_H

#include <stdlib.h>
#include <string.h>

#define HOST_ARGS_MAX 64

/* Split args[0..n) into the sets (set_vr, set_value, *n_set) and the printed references (vr);
 * returns how many are printed. */
static int host_args(int n, char **args, unsigned int *set_vr, double *set_value, int *n_set, unsigned int *vr) {
    int k = 0;
    if (n > HOST_ARGS_MAX) n = HOST_ARGS_MAX;
    for (int i = 0; i < n; i++) {
        char *eq = strchr(args[i], '=');
        if (eq && *n_set < HOST_ARGS_MAX) {
            set_vr[*n_set] = (unsigned int)strtoul(args[i], NULL, 10);
            set_value[(*n_set)++] = strtod(eq + 1, NULL);
        } else {
            vr[k++] = (unsigned int)strtoul(args[i], NULL, 10);
        }
    }
    return k;
}

#endif
