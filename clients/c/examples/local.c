/* Predicts for the errors given on the command line in this process, on the snapshot the
 * daemon publishes (local mode), and prints each answer as predict.c does:
 *   local NAME e1,e2,... [e1,e2,... ...]
 * (NAME: the database a latticedb daemon serves). Exit status 0 on success. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "latticedb.h"

static int fail(int32_t status) {
    char message[512];
    ldb_last_error(message, sizeof message);
    fprintf(stderr, "latticedb: %s: %s\n", ldb_status_text(status), message);
    return 1;
}

int main(int argc, char** argv) {
    if (argc < 3) {
        fprintf(stderr, "usage: %s NAME e1,e2,... [...]\n", argv[0]);
        return 2;
    }
    ldb_local* local = NULL;
    int32_t status = ldb_local_connect(argv[1], 20000, &local);
    if (status != LDB_OK) return fail(status);
    /* Until a first snapshot is installed the answers come through the daemon; wait for it
     * here so that every answer below is computed in this process. */
    status = ldb_local_wait(local, 20000);
    if (status != LDB_OK) return fail(status);
    uint32_t is_local = 0;
    uint64_t generation = 0;
    status = ldb_local_status(local, &is_local, &generation);
    if (status != LDB_OK) return fail(status);
    printf("local %u generation %llu\n", is_local, (unsigned long long)generation);
    for (int a = 2; a < argc; a++) {
        double error[LDB_MAX_DIMS];
        size_t dims = 0;
        char* text = argv[a];
        for (char* part = strtok(text, ","); part != NULL && dims < LDB_MAX_DIMS;
             part = strtok(NULL, ","))
            error[dims++] = strtod(part, NULL);
        ldb_prediction p;
        status = ldb_local_predict(local, error, dims, LDB_VERDICT_CAUTIOUS, &p);
        if (status != LDB_OK) return fail(status);
        printf("known %u success %u conservative %u cell %u margin %a e_y", p.known, p.success,
               p.success_conservative, p.cell, p.margin_lattice_units);
        for (unsigned j = 0; j < p.output_dims; j++) printf(" %a", p.e_y[j]);
        printf("\n");
        status = ldb_local_predict(local, error, dims, LDB_VERDICT_SMOOTH, &p);
        if (status != LDB_OK) return fail(status);
        printf("smooth %u verdict %u\n", p.success, p.verdict);
    }
    /* A wrong dimension is refused with the library's message. */
    ldb_prediction p;
    double three[3] = {0, 0, 0};
    status = ldb_local_predict(local, three, 3, LDB_VERDICT_CAUTIOUS, &p);
    if (status == LDB_OK) return 1;
    char message[512];
    ldb_last_error(message, sizeof message);
    printf("refused %d: %s\n", status, message);
    ldb_local_close(local);
    return 0;
}
