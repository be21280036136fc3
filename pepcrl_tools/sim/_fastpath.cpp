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

#include <cmath>
#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

namespace {
using Names = std::vector<std::string>;
const Names& names(const void* handle) { return *static_cast<const Names*>(handle); }
}  // namespace

extern "C" {

int32_t fp_abi(void) { return 5; }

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

// The background vehicles due for a new destination: of the vehicles ids[rows[k]]
// (every vehicle when rows is null), those on the last two edges of their route
// (route index >= 0 and >= route_len[row] - 2; a route index that throws reads -1, as
// the world's fallback has it). Writes their positions k in order into due and
// returns how many.
int64_t fp_route_due(const void* vehicles, const int64_t* rows, int64_t n,
                     const int64_t* route_len, int64_t* due) {
    const Names& ids = names(vehicles);
    int64_t count = 0;
    for (int64_t k = 0; k < n; ++k) {
        const int64_t row = rows ? rows[k] : k;
        int64_t index;
        try {
            index = libsumo::Vehicle::getRouteIndex(ids[row]);
        } catch (...) {
            index = -1;
        }
        if (index >= 0 && route_len[row] - 2 <= index) due[count++] = k;
    }
    return count;
}

// The jam fuse's poll of the vehicles ids[rows[k]] (every vehicle when rows is null):
// each whose ask_from[row] <= tick has its waiting time read (0.0 where the getter
// throws) and ask_from[row] set to tick + (slack - wait) / dt; the rows of those that
// waited jam seconds or more are written in order into jammed. Returns how many.
int64_t fp_jam_poll(const void* vehicles, const int64_t* rows, int64_t n, double* ask_from,
                    double tick, double slack, double dt, double jam, int64_t* jammed) {
    const Names& ids = names(vehicles);
    int64_t count = 0;
    for (int64_t k = 0; k < n; ++k) {
        const int64_t row = rows ? rows[k] : k;
        if (!(ask_from[row] <= tick)) continue;
        double wait;
        try {
            wait = libsumo::Vehicle::getWaitingTime(ids[row]);
        } catch (...) {
            wait = 0.0;
        }
        ask_from[row] = tick + (slack - wait) / dt;
        if (wait >= jam) jammed[count++] = row;
    }
    return count;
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
//
// bv receives BV_t: bv_raw (every vehicle on each of the n_lanes lanes) less the agents
// on each lane, clipped to 0..32767 (int16).
int64_t fp_agents(const void* agents, const void* lanes, int32_t* lane, uint8_t* internal,
                  float* out, const int64_t* bv_raw, int64_t n_lanes, int16_t* bv) {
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
    std::vector<int64_t> count(bv_raw, bv_raw + n_lanes);
    for (size_t i = 0; i < v; ++i)
        if (lane[i] >= 0) --count[lane[i]];
    for (int64_t j = 0; j < n_lanes; ++j) {
        const int64_t c = count[j] < 0 ? 0 : count[j];
        bv[j] = static_cast<int16_t>(c > 32767 ? 32767 : c);
    }
    return 0;
}

// capture.capture_possible, the same double arithmetic in the same order (so the same
// answer): may any pursuer come within slack + 1e-6 + both distances travelled of an
// evader, and if so, do the fronts' straight-line relative motions come closer than
// slack + 1e-6? now and prev hold the agents' float32 fields in the frame's layout
// (x y pairs at [v, 3v)), pursuers 0..n-1 and evaders n..n+m-1 of the v = n + m agents.
static bool may_come_within(const float* now, const float* prev, int64_t n, int64_t m,
                            double slack) {
    const int64_t v = n + m;
    std::vector<double> e_move(static_cast<size_t>(m));
    for (int64_t j = 0; j < m; ++j) {
        const int64_t k = v + 2 * (n + j);
        const double mx = static_cast<double>(now[k]) - static_cast<double>(prev[k]);
        const double my = static_cast<double>(now[k + 1]) - static_cast<double>(prev[k + 1]);
        e_move[j] = std::sqrt(mx * mx + my * my);
    }
    slack += 1e-6;
    for (int64_t i = 0; i < n; ++i) {
        const int64_t k = v + 2 * i;
        const double px = now[k], py = now[k + 1];
        const double mx = px - static_cast<double>(prev[k]);
        const double my = py - static_cast<double>(prev[k + 1]);
        const double p_reach = slack + std::sqrt(mx * mx + my * my);
        for (int64_t j = 0; j < m; ++j) {
            const int64_t q = v + 2 * (n + j);
            const double dx = px - static_cast<double>(now[q]);
            const double dy = py - static_cast<double>(now[q + 1]);
            const double reach = p_reach + e_move[j];
            if (dx * dx + dy * dy < reach * reach) return true;
        }
    }
    return false;
}

static bool fronts_come_within(const float* now, const float* prev, int64_t n, int64_t m,
                               double reach) {
    const int64_t v = n + m;
    const double r2 = reach * reach;
    for (int64_t i = 0; i < n; ++i) {
        const int64_t k = v + 2 * i;
        const double px1 = now[k], py1 = now[k + 1], px0 = prev[k], py0 = prev[k + 1];
        for (int64_t j = 0; j < m; ++j) {
            const int64_t q = v + 2 * (n + j);
            const double ex1 = now[q], ey1 = now[q + 1], ex0 = prev[q], ey0 = prev[q + 1];
            const double ax = px0 - ex0, ay = py0 - ey0;
            const double bx = (px1 - px0) - (ex1 - ex0), by = (py1 - py0) - (ey1 - ey0);
            const double bb = bx * bx + by * by;
            double t = 0.0;
            if (bb > 0.0) {
                const double u = -(ax * bx + ay * by) / bb;
                t = u > 0.0 ? u : 0.0;  // Python's max(0.0, u): 0.0 unless u > 0
                t = t < 1.0 ? t : 1.0;  // min(1.0, t): t unless t < 1 fails
            }
            const double rx = ax + t * bx, ry = ay + t * by;
            if (rx * rx + ry * ry < r2) return true;
        }
    }
    return false;
}

int32_t fp_may_capture(const float* now, const float* prev, int64_t n, int64_t m,
                       double slack) {
    if (!may_come_within(now, prev, n, m, slack)) return 0;
    return fronts_come_within(now, prev, n, m, slack + 1e-6) ? 1 : 0;
}

}  // extern "C"
