/* Predicts for the errors given on the command line and prints each answer, the floats as
 * hexadecimal (exact), and its verdict by the smooth boundary model:
 *   predict NAME e1,e2,... [e1,e2,... ...]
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
    /* How long to wait for the daemon (LATTICEDB_TIMEOUT_MS, default 20 s). */
    const char* timeout = getenv("LATTICEDB_TIMEOUT_MS");
    ldb_client* client = NULL;
    int32_t status = ldb_connect(argv[1], timeout ? (uint32_t)strtoul(timeout, NULL, 10) : 20000, &client);
    if (status != LDB_OK) return fail(status);
    ldb_info info;
    status = ldb_describe(client, &info);
    if (status != LDB_OK) return fail(status);
    printf("database %s dims %u outputs %u generation %llu\n", info.subtask, info.dims,
           info.output_dims, (unsigned long long)info.generation);
    for (int a = 2; a < argc; a++) {
        double error[LDB_MAX_DIMS];
        size_t dims = 0;
        char* text = argv[a];
        for (char* part = strtok(text, ","); part != NULL && dims < LDB_MAX_DIMS;
             part = strtok(NULL, ","))
            error[dims++] = strtod(part, NULL);
        ldb_prediction p;
        status = ldb_predict(client, error, dims, &p);
        if (status != LDB_OK) return fail(status);
        printf("known %u success %u conservative %u cell %u margin %a e_y", p.known, p.success,
               p.success_conservative, p.cell, p.margin_lattice_units);
        for (unsigned j = 0; j < p.output_dims; j++) printf(" %a", p.e_y[j]);
        printf("\n");
        /* The same error judged by the smooth verdict (a model over every ray). */
        status = ldb_predict_verdict(client, error, dims, LDB_VERDICT_SMOOTH, &p);
        if (status != LDB_OK) return fail(status);
        printf("smooth %u verdict %u\n", p.success, p.verdict);
    }
    ldb_close(client);
    return 0;
}
