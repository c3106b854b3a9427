/* The double integrator as an FMI 2.0 co-simulation FMU (build_fmu.py compiles it). */
#include "fmi2Functions.h"
#include "double_integrator.h"

typedef struct {
    double r[NV];
    long steps;
    char *name;
    fmi2CallbackFunctions cb;
} Inst;

static void logmsg(Inst *c, fmi2Status s, const char *msg) {
    if (c->cb.logger) c->cb.logger(c->cb.componentEnvironment, c->name, s, "logStatusError", "%s", msg);
}

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    (void)c; (void)on; (void)n; (void)cat; return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                              fmi2String resourceLocation, const fmi2CallbackFunctions* functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)resourceLocation; (void)visible; (void)loggingOn;
    if (fmuType != fmi2CoSimulation || !guid || strcmp(guid, MODEL_GUID) != 0) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              "fmi2Instantiate: wrong fmuType or GUID '%s' (expected '%s')",
                              guid ? guid : "(null)", MODEL_GUID);
        return NULL;
    }
    Inst *c = (Inst*)calloc(1, sizeof(Inst));
    if (!c) return NULL;
    { const char *nm = instanceName ? instanceName : ""; size_t L = strlen(nm) + 1;
      c->name = (char*)malloc(L); if (c->name) memcpy(c->name, nm, L); }
    if (functions) c->cb = *functions;
    return c;
}

void fmi2FreeInstance(fmi2Component c) {
    Inst *i = (Inst*)c; if (!i) return; free(i->name); free(i);
}
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stopDef, fmi2Real tStop) {
    (void)c; (void)tolDef; (void)tol; (void)t0; (void)stopDef; (void)tStop; return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Inst *i = (Inst*)c;
    i->r[X] = i->r[X0]; i->r[Y] = i->r[Y0]; i->r[VX] = i->r[VX0]; i->r[VY] = i->r[VY0];
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) {
    Inst *i = (Inst*)c; memset(i->r, 0, sizeof i->r); i->steps = 0; return fmi2OK; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Inst *i = (Inst*)c;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] >= NV) { logmsg(i, fmi2Error, "fmi2GetReal: bad value reference"); return fmi2Error; }
        v[k] = i->r[vr[k]];
    }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Inst *i = (Inst*)c;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] >= NV) { logmsg(i, fmi2Error, "fmi2SetReal: bad value reference"); return fmi2Error; }
        i->r[vr[k]] = v[k];
    }
    return fmi2OK;
}
#ifndef OMIT_DOSTEP
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Inst *i = (Inst*)c; (void)t; (void)noSetPrior;
    if (FAIL_AFTER >= 0 && i->steps >= FAIL_AFTER) {
        logmsg(i, fmi2Error, "fmi2DoStep: simulated plant failure");
        return fmi2Error;
    }
    euler(i->r, h);
    i->steps++;
    return fmi2OK;
}
#endif
