/*
 * FMU states.  The states handed out are registered with their instance: a
 * pointer that is not one of them (a state of another instance, one freed
 * already) is refused instead of followed.  A serialized state starts with a
 * header (this model's GUID, the state of the call sequence, the time, a
 * checksum of the rest) checked before the bytes reach Python: garbage, zeros
 * or the state of another FMU are refused with fmi2Error.
 */
#include "shim.h"  /* first: it defines _GNU_SOURCE */

#include <math.h>
#include <stdlib.h>
#include <string.h>

static State *find_state(Shim *s, fmi2FMUstate state) {
    State *p;
    for (p = s->states; p && p != (State *)state; p = p->next) {}
    return p;
}

/* Free every state of S (its instance is being freed). */
void free_states(Shim *s) {
    fmi2FreeFMUstateTYPE *free_state = (fmi2FreeFMUstateTYPE *)sym("fmi2FreeFMUstate");
    while (s->states) {
        State *st = s->states;
        s->states = st->next;
        if (free_state && s->state != FATAL) free_state(s->inner, &st->inner);
        free(st);
    }
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    ENTER("fmi2GetFMUstate", MASK_FMUstate)
    INNER(fmi2GetFMUstate)
    fmi2FreeFMUstateTYPE *free_state = (fmi2FreeFMUstateTYPE *)sym("fmi2FreeFMUstate");
    State *old = NULL, *w;
    fmi2FMUstate inner = NULL;
    if (!state) {
        shim_log(s, fmi2Error, "fmi2GetFMUstate: the state pointer is NULL");
        return fmi2Error;
    }
    if (*state) {
        old = find_state(s, *state);
        if (!old) {
            shim_log(s, fmi2Error, "fmi2GetFMUstate: *FMUstate is neither NULL nor a state of "
                     "this instance; pass NULL to get a new state");
            return fmi2Error;
        }
    }
    begin(s);
    fmi2Status st = end(s, f(s->inner, &inner));
    if (st > fmi2Warning) return st;
    if (old) {
        if (free_state) free_state(s->inner, &old->inner);
        w = old;
    } else {
        w = (State *)calloc(1, sizeof(State));
        if (!w) {
            if (free_state) free_state(s->inner, &inner);
            shim_log(s, fmi2Error, "fmi2GetFMUstate: out of memory");
            return fmi2Error;
        }
        w->next = s->states;
        s->states = w;
    }
    w->inner = inner;
    w->state = s->state;
    w->time = s->time;
    *state = w;
    return st;
}

static State *known_state(Shim *s, const char *call, fmi2FMUstate state) {
    State *w = state ? find_state(s, state) : NULL;
    if (!w) shim_log(s, fmi2Error, "%s: %p is not a state of this instance (got from its "
                     "fmi2GetFMUstate or fmi2DeSerializeFMUstate and not freed); the call was "
                     "ignored", call, state);
    return w;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    ENTER("fmi2SetFMUstate", MASK_FMUstate)
    INNER(fmi2SetFMUstate)
    State *w = known_state(s, "fmi2SetFMUstate", state);
    if (!w) return fmi2Error;
    begin(s);
    fmi2Status st = end(s, f(s->inner, w->inner));
    if (st <= fmi2Warning) {
        s->state = w->state;
        s->time = w->time;
    }
    return st;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    ENTER("fmi2FreeFMUstate", MASK_FMUstate)
    INNER(fmi2FreeFMUstate)
    State **p;
    if (!state || !*state) return fmi2OK;  /* nothing to free */
    for (p = &s->states; *p && *p != (State *)*state; p = &(*p)->next) {}
    if (!*p) {
        known_state(s, "fmi2FreeFMUstate", *state);
        return fmi2Error;
    }
    State *w = *p;
    *p = w->next;
    begin(s);
    fmi2Status st = end(s, f(s->inner, &w->inner));
    free(w);
    *state = NULL;
    return st;
}

/* Serialized state: header, GUID, then the inner binary's bytes. */
#define MAGIC "AUV2SMS1"
typedef struct {
    char magic[8];
    uint32_t state;
    uint32_t guid_len;
    double time;
    uint64_t checksum;  /* FNV-1a of the inner bytes */
    uint64_t inner_len;
} Header;

static uint64_t fnv1a(const unsigned char *p, size_t n) {
    uint64_t h = 1469598103934665603ULL;
    for (size_t i = 0; i < n; i++) {
        h ^= p[i];
        h *= 1099511628211ULL;
    }
    return h;
}

static fmi2Status inner_size(Shim *s, State *w, size_t *n) {
    INNER(fmi2SerializedFMUstateSize)
    begin(s);
    return end(s, f(s->inner, w->inner, n));
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    ENTER("fmi2SerializedFMUstateSize", MASK_FMUstate)
    State *w = known_state(s, "fmi2SerializedFMUstateSize", state);
    size_t n = 0;
    if (!w || !size) return fmi2Error;
    fmi2Status st = inner_size(s, w, &n);
    if (st <= fmi2Warning) *size = sizeof(Header) + strlen(s->guid) + n;
    return st;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[],
                                 size_t size) {
    ENTER("fmi2SerializeFMUstate", MASK_FMUstate)
    INNER(fmi2SerializeFMUstate)
    State *w = known_state(s, "fmi2SerializeFMUstate", state);
    size_t n = 0, g = strlen(s->guid);
    Header h;
    if (!w) return fmi2Error;
    fmi2Status st = inner_size(s, w, &n);
    if (st > fmi2Warning) return st;
    if (!bytes || size < sizeof(Header) + g + n) {
        shim_log(s, fmi2Error, "fmi2SerializeFMUstate: the buffer has %zu bytes, the state needs "
                 "%zu (fmi2SerializedFMUstateSize)", size, sizeof(Header) + g + n);
        return fmi2Error;
    }
    begin(s);
    st = end(s, f(s->inner, w->inner, bytes + sizeof(Header) + g, n));
    if (st > fmi2Warning) return st;
    memcpy(h.magic, MAGIC, 8);
    h.state = (uint32_t)w->state;
    h.guid_len = (uint32_t)g;
    h.time = w->time;
    h.inner_len = n;
    h.checksum = fnv1a((const unsigned char *)bytes + sizeof(Header) + g, n);
    memcpy(bytes, &h, sizeof(Header));
    memcpy(bytes + sizeof(Header), s->guid, g);
    return st;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                   fmi2FMUstate *state) {
    ENTER("fmi2DeSerializeFMUstate", MASK_FMUstate)
    INNER(fmi2DeSerializeFMUstate)
    fmi2FreeFMUstateTYPE *free_state = (fmi2FreeFMUstateTYPE *)sym("fmi2FreeFMUstate");
    Header h;
    size_t g = strlen(s->guid);
    fmi2FMUstate inner = NULL;
    if (!state) {
        shim_log(s, fmi2Error, "fmi2DeSerializeFMUstate: the state pointer is NULL");
        return fmi2Error;
    }
    if (!bytes || size < sizeof(Header) || memcmp(bytes, MAGIC, 8) != 0) {
        shim_log(s, fmi2Error, "fmi2DeSerializeFMUstate: %zu bytes that are not a state "
                 "serialized by this FMU (no header); nothing was changed", size);
        return fmi2Error;
    }
    memcpy(&h, bytes, sizeof(Header));
    if (h.guid_len > size - sizeof(Header) || h.guid_len != g ||
        memcmp(bytes + sizeof(Header), s->guid, g) != 0) {
        int shown = h.guid_len <= size - sizeof(Header) && h.guid_len < 200 ? (int)h.guid_len : 0;
        shim_log(s, fmi2Error, "fmi2DeSerializeFMUstate: the state is of another FMU (GUID "
                 "'%.*s', this one is '%s'); nothing was changed", shown,
                 bytes + sizeof(Header), s->guid);
        return fmi2Error;
    }
    if (h.inner_len != size - sizeof(Header) - g ||
        h.checksum != fnv1a((const unsigned char *)bytes + sizeof(Header) + g, h.inner_len) ||
        !(h.state & ALIVE) || (h.state & (h.state - 1)) || !isfinite(h.time)) {
        shim_log(s, fmi2Error, "fmi2DeSerializeFMUstate: the serialized state is corrupted "
                 "(its size or checksum does not match); nothing was changed");
        return fmi2Error;
    }
    if (!(h.state & (s->me ? ME_STATES : CS_STATES))) {
        shim_log(s, fmi2Error, "fmi2DeSerializeFMUstate: the state is of a %s instance, this "
                 "one is for %s; nothing was changed", s->me ? "co-simulation" : "model-exchange",
                 s->me ? "model exchange" : "co-simulation");
        return fmi2Error;
    }
    begin(s);
    fmi2Status st = end(s, f(s->inner, bytes + sizeof(Header) + g, h.inner_len, &inner));
    if (st > fmi2Warning) return st;
    State *w = (State *)calloc(1, sizeof(State));
    if (!w) {
        if (free_state) free_state(s->inner, &inner);
        shim_log(s, fmi2Error, "fmi2DeSerializeFMUstate: out of memory");
        return fmi2Error;
    }
    w->inner = inner;
    w->state = (int)h.state;
    w->time = h.time;
    w->next = s->states;
    s->states = w;
    *state = w;
    return st;
}
