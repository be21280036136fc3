// The world's per-object libsumo reads in one compiled loop each (issue 17).
//
// Through libsumo's Python bindings every getter call converts a Python str to a
// std::string, crosses SWIG's wrapper and boxes its result: about 0.1 us a call around
// 0.05-0.1 us of SUMO's own work, and a world step makes hundreds of them (one per lane,
// one per background vehicle at detail `full`). Here the same libsumo C++ functions the
// bindings call are called on the same simulation (the symbols of libsumo's compiled
// Python module, made global before this library is loaded), over ID lists converted
// once, with the results written straight into numpy buffers. Same functions, same
// values: `pepcrl_tools/sim/fastpath.py` loads it and falls back to the bindings.
//
// Every function returns 0, or 1 + the index of the item whose getter threw, for the
// caller to redo the call through the bindings (which raise as they always did).
#include <libsumo/Lane.h>
#include <libsumo/Vehicle.h>

#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

namespace {
using Names = std::vector<std::string>;
const Names& names(const void* handle) { return *static_cast<const Names*>(handle); }
}  // namespace

extern "C" {

int32_t fp_abi(void) { return 2; }

// A list of SUMO IDs, converted once (UTF-8, NUL-terminated).
void* fp_names(const char* const* ids, int64_t n) { return new Names(ids, ids + n); }

void fp_free(void* handle) { delete static_cast<Names*>(handle); }

// Vehicles on each normal lane: out[target[i]] += lane_getLastStepVehicleNumber(lanes[i])
// for every counted lane i (normal and junction-internal), out having n_out entries.
int64_t fp_lane_counts(const void* lanes, const int64_t* target, int64_t* out, int64_t n_out) {
    const Names& ids = names(lanes);
    for (int64_t j = 0; j < n_out; ++j) out[j] = 0;
    for (size_t i = 0; i < ids.size(); ++i) {
        try {
            out[target[i]] += libsumo::Lane::getLastStepVehicleNumber(ids[i]);
        } catch (...) {
            return 1 + static_cast<int64_t>(i);
        }
    }
    return 0;
}

// Route index of the vehicles ids[rows[k]] (every vehicle when rows is null): -1 where
// the getter throws (not driving, or unknown), as the world's fallback has it.
int64_t fp_route_index(const void* vehicles, const int64_t* rows, int64_t n, int64_t* out) {
    const Names& ids = names(vehicles);
    for (int64_t k = 0; k < n; ++k) {
        const std::string& id = ids[rows ? rows[k] : k];
        try {
            out[k] = libsumo::Vehicle::getRouteIndex(id);
        } catch (...) {
            out[k] = -1;
        }
    }
    return 0;
}

// Waiting time of the vehicles ids[rows[k]]: 0.0 where the getter throws.
int64_t fp_waiting_time(const void* vehicles, const int64_t* rows, int64_t n, double* out) {
    const Names& ids = names(vehicles);
    for (int64_t k = 0; k < n; ++k) {
        const std::string& id = ids[rows ? rows[k] : k];
        try {
            out[k] = libsumo::Vehicle::getWaitingTime(id);
        } catch (...) {
            out[k] = 0.0;
        }
    }
    return 0;
}

// 2-D positions of every vehicle, as float32 (x, y) pairs (the cast numpy makes).
int64_t fp_positions(const void* vehicles, float* out) {
    const Names& ids = names(vehicles);
    for (size_t i = 0; i < ids.size(); ++i) {
        try {
            const libsumo::TraCIPosition p = libsumo::Vehicle::getPosition(ids[i], false);
            out[2 * i] = static_cast<float>(p.x);
            out[2 * i + 1] = static_cast<float>(p.y);
        } catch (...) {
            return 1 + static_cast<int64_t>(i);
        }
    }
    return 0;
}

// SUMO lane IDs (normal and junction-internal) to the index of the normal lane each
// counts as (the world's lane_of map).
void* fp_lane_index(const char* const* ids, const int32_t* index, int64_t n) {
    auto* m = new std::unordered_map<std::string, int32_t>();
    m->reserve(static_cast<size_t>(n));
    for (int64_t i = 0; i < n; ++i) (*m)[ids[i]] = index[i];
    return m;
}

void fp_free_lane_index(void* handle) {
    delete static_cast<std::unordered_map<std::string, int32_t>*>(handle);
}

// The pursuers' and evaders' state, what their subscriptions to VAR_LANE_ID,
// VAR_LANEPOSITION, VAR_POSITION, VAR_SPEED and VAR_ANGLE report, read by the same
// getters. For V agents: lane[i] is the index of the lane agent i is on (-1: a lane
// the map lacks; -2: none, because it has not departed, is teleporting or is gone),
// internal[i] whether that lane is junction-internal, and out holds the float32 fields
// in the frame's layout: lane positions (V, 0 on an internal lane), x y pairs (2V),
// speeds (V), angles (V). An agent with lane -2 has its fields left as they were.
int64_t fp_agents(const void* agents, const void* lanes, int32_t* lane, uint8_t* internal,
                  float* out) {
    const Names& ids = names(agents);
    const auto& index = *static_cast<const std::unordered_map<std::string, int32_t>*>(lanes);
    const size_t v = ids.size();
    for (size_t i = 0; i < v; ++i) {
        const std::string& id = ids[i];
        std::string lane_id;
        try {
            lane_id = libsumo::Vehicle::getLaneID(id);
        } catch (...) {
            lane[i] = -2;
            continue;
        }
        if (lane_id.empty()) {
            lane[i] = -2;
            continue;
        }
        const auto it = index.find(lane_id);
        lane[i] = it == index.end() ? -1 : it->second;
        const bool on_internal = lane_id[0] == ':';
        internal[i] = on_internal ? 1 : 0;
        try {
            const libsumo::TraCIPosition p = libsumo::Vehicle::getPosition(id, false);
            out[i] = on_internal ? 0.0f : static_cast<float>(libsumo::Vehicle::getLanePosition(id));
            out[v + 2 * i] = static_cast<float>(p.x);
            out[v + 2 * i + 1] = static_cast<float>(p.y);
            out[3 * v + i] = static_cast<float>(libsumo::Vehicle::getSpeed(id));
            out[4 * v + i] = static_cast<float>(libsumo::Vehicle::getAngle(id));
        } catch (...) {
            return 1 + static_cast<int64_t>(i);
        }
    }
    return 0;
}

}  // extern "C"
