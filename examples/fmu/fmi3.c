/* The double integrator as an FMI 3.0 co-simulation FMU (build_fmu.py compiles it). */
#include "fmi3Functions.h"
#include "double_integrator.h"

typedef struct {
    double r[NV];
    long steps;
    double time;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} Inst;

static void logmsg(Inst *c, fmi3Status s, const char *msg) {
    if (c->log) c->log(c->env, s, "logStatusError", msg);
}

const char* fmi3GetVersion(void) { return fmi3Version; }
fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cat[]) {
    (void)c; (void)on; (void)n; (void)cat; return fmi3OK; }

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String token, fmi3String resourcePath,
        fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
        const fmi3ValueReference req[], size_t nReq, fmi3InstanceEnvironment env,
        fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback iu) {
    (void)instanceName; (void)resourcePath; (void)visible; (void)loggingOn; (void)eventModeUsed;
    (void)earlyReturnAllowed; (void)req; (void)nReq; (void)iu;
    if (!token || strcmp(token, MODEL_GUID) != 0) {
        if (logMessage) logMessage(env, fmi3Error, "logStatusError",
                                   "fmi3InstantiateCoSimulation: wrong instantiationToken");
        return NULL;
    }
    Inst *c = (Inst*)calloc(1, sizeof(Inst));
    if (!c) return NULL;
    c->env = env; c->log = logMessage;
    return c;
}
void fmi3FreeInstance(fmi3Instance c) { free(c); }
fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol,
        fmi3Float64 t0, fmi3Boolean stopDef, fmi3Float64 tStop) {
    (void)tolDef; (void)tol; (void)stopDef; (void)tStop; ((Inst*)c)->time = t0; return fmi3OK; }
fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    Inst *i = (Inst*)c;
    i->r[X] = i->r[X0]; i->r[Y] = i->r[Y0]; i->r[VX] = i->r[VX0]; i->r[VY] = i->r[VY0];
    return fmi3OK;
}
fmi3Status fmi3EnterStepMode(fmi3Instance c) { (void)c; return fmi3OK; }
fmi3Status fmi3Terminate(fmi3Instance c) { (void)c; return fmi3OK; }
fmi3Status fmi3Reset(fmi3Instance c) {
    Inst *i = (Inst*)c; memset(i->r, 0, sizeof i->r); i->steps = 0; return fmi3OK; }

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 v[], size_t nv) {
    Inst *i = (Inst*)c; (void)nv;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] == 100) { v[k] = i->time; continue; }   /* 'time' (independent) */
        if (vr[k] >= NV) { logmsg(i, fmi3Error, "fmi3GetFloat64: bad value reference"); return fmi3Error; }
        v[k] = i->r[vr[k]];
    }
    return fmi3OK;
}
fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 v[], size_t nv) {
    Inst *i = (Inst*)c; (void)nv;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] >= NV) { logmsg(i, fmi3Error, "fmi3SetFloat64: bad value reference"); return fmi3Error; }
        i->r[vr[k]] = v[k];
    }
    return fmi3OK;
}
#ifndef OMIT_DOSTEP
fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSetPrior,
        fmi3Boolean* eventNeeded, fmi3Boolean* terminate, fmi3Boolean* earlyReturn, fmi3Float64* lastT) {
    Inst *i = (Inst*)c; (void)noSetPrior;
    *eventNeeded = fmi3False; *terminate = fmi3False; *earlyReturn = fmi3False;
    if (FAIL_AFTER >= 0 && i->steps >= FAIL_AFTER) {
        logmsg(i, fmi3Error, "fmi3DoStep: simulated plant failure");
        *lastT = t;
        return fmi3Error;
    }
    euler(i->r, h);
    i->steps++;
    i->time = t + h;
    *lastT = i->time;
    return fmi3OK;
}
#endif
