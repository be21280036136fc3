// The world's per-object libsumo reads in one compiled loop each (issue 17).
//
// Through libsumo's Python bindings every getter call converts a Python str to a
// std::string, crosses SWIG's wrapper and boxes its result: about 0.1 us a call around
// 0.05-0.1 us of SUMO's own work, and a world step makes hundreds of them (one per lane,
// one per background vehicle at detail `full`). Here the same libsumo C++ functions the
// bindings call are called on the same simulation (this library is linked against
// libsumo's compiled Python module, the copy already loaded), over ID lists converted
// once, with the results written straight into numpy buffers. Same functions, same
// values: `pepcrl_tools/sim/fastpath.py` loads it and falls back to the bindings.
//
// A CPython extension module (`_fastpath`), its functions METH_FASTCALL: a ctypes call
// costs some 9,000 instructions in argument conversion and libffi, more than most of
// the loops it would run. Buffers are passed as their addresses (Python ints, found
// once per episode by fastpath.Reads), ID lists as handles made by `names`.
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <libsumo/Lane.h>
#include <libsumo/Vehicle.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

namespace {
using Names = std::vector<std::string>;
const Names& names(const void* handle) { return *static_cast<const Names*>(handle); }
}  // namespace

namespace {

constexpr int ABI = 12;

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

// changeTarget(vehicle, edge), then the length in edges of the vehicle's new route into
// *route_len: 0, or 1 where changeTarget threw (route_len untouched), 2 where only the
// route's read did.
int64_t fp_change_target(const char* vehicle, const char* edge, int64_t* route_len) {
    const std::string id(vehicle);
    try {
        libsumo::Vehicle::changeTarget(id, edge);
    } catch (...) {
        return 1;
    }
    try {
        *route_len = static_cast<int64_t>(libsumo::Vehicle::getRoute(id).size());
    } catch (...) {
        return 2;
    }
    return 0;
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

// 2-D positions of the vehicles on the road, in order, as float32 (x, y) pairs (the
// cast numpy makes) packed from out[0]: a vehicle SUMO has not inserted yet reads
// INVALID_DOUBLE_VALUE (-2^30) and is left out, as the world's fallback drops an x of
// -1e9 or less (compared in float32). Returns how many were kept, or -(1 + i) where
// vehicle i's getter threw.
int64_t fp_positions(const void* vehicles, float* out) {
    const Names& ids = names(vehicles);
    int64_t kept = 0;
    for (size_t i = 0; i < ids.size(); ++i) {
        try {
            const libsumo::TraCIPosition p = libsumo::Vehicle::getPosition(ids[i], false);
            const float x = static_cast<float>(p.x);
            if (!(x > -1e9f)) continue;
            out[2 * kept] = x;
            out[2 * kept + 1] = static_cast<float>(p.y);
            ++kept;
        } catch (...) {
            return -1 - static_cast<int64_t>(i);
        }
    }
    return kept;
}

using LaneIndex = std::unordered_map<std::string, int32_t>;
// The pursuers' and evaders' state, what their subscriptions to VAR_LANE_ID,
// VAR_LANEPOSITION, VAR_POSITION, VAR_SPEED and VAR_ANGLE report, read by the same
// getters. For V agents: lane[i] is the index of the lane agent i is on (-1: a lane
// the map lacks; -2: none, because it has not departed, is teleporting or is gone),
// internal[i] whether that lane is junction-internal, and out holds the float32 fields
// in the frame's layout: lane positions (V, 0 on an internal lane), x y pairs (2V),
// speeds (V), angles (V). An agent with lane -2 has zeros there.
//
// bv receives BV_t: bv_raw (every vehicle on each of the n_lanes lanes) less the agents
// on each lane, clipped to 0..32767 (int16).
int64_t fp_agents(const void* agents, const void* lanes, int32_t* lane, uint8_t* internal,
                  float* out, const int64_t* bv_raw, int64_t n_lanes, int16_t* bv) {
    const Names& ids = names(agents);
    const auto& index = *static_cast<const LaneIndex*>(lanes);
    const size_t v = ids.size();
    for (size_t i = 0; i < v; ++i) {
        const std::string& id = ids[i];
        std::string lane_id;
        try {
            lane_id = libsumo::Vehicle::getLaneID(id);
        } catch (...) {
            lane_id.clear();
        }
        if (lane_id.empty()) {
            lane[i] = -2;
            internal[i] = 0;
            out[i] = out[v + 2 * i] = out[v + 2 * i + 1] = out[3 * v + i] = out[4 * v + i] = 0.0f;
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

int64_t fp_may_capture(const float* now, const float* prev, int64_t n, int64_t m,
                       double slack) {
    if (!may_come_within(now, prev, n, m, slack)) return 0;
    return fronts_come_within(now, prev, n, m, slack + 1e-6) ? 1 : 0;
}

// capture.py's rules, per pair, in double precision: the same formulas as its numpy code
// (not bit for bit: numpy may round a sum or a sine in another order, by some 1e-13 m at
// these distances). Used only to rule pairs out: a pair is "near" when its distance here
// is below d_min plus a micrometre, and only then does capture_matrix decide.
struct Vec {
    double x, y;
};

Vec heading(double deg) {
    constexpr double pi = 3.14159265358979323846;
    const double rad = deg * (pi / 180.0);
    return {std::sin(rad), std::cos(rad)};
}

double point_segment(Vec p, Vec a, Vec b) {
    const double abx = b.x - a.x, aby = b.y - a.y;
    const double denom = abx * abx + aby * aby;
    double t = denom > 0.0 ? ((p.x - a.x) * abx + (p.y - a.y) * aby) / denom : 0.0;
    t = t < 0.0 ? 0.0 : (t > 1.0 ? 1.0 : t);
    const double dx = p.x - (a.x + t * abx), dy = p.y - (a.y + t * aby);
    return std::sqrt(dx * dx + dy * dy);
}

double cross(Vec o, Vec a, Vec b) { return (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x); }

double segment_distance(Vec a0, Vec a1, Vec b0, Vec b1) {
    const double d1 = cross(b0, b1, a0), d2 = cross(b0, b1, a1);
    const double d3 = cross(a0, a1, b0), d4 = cross(a0, a1, b1);
    if (d1 * d2 < 0 && d3 * d4 < 0) return 0.0;
    return std::min(std::min(point_segment(a0, b0, b1), point_segment(a1, b0, b1)),
                    std::min(point_segment(b0, a0, a1), point_segment(b1, a0, a1)));
}

// One vehicle's body at instant tau of the step: front interpolated linearly, heading
// interpolated and normalised (left as it is when shorter than 1e-9), rear `length`
// behind the front along it.
void body(Vec x0, double a0, Vec x1, double a1, double tau, double length, Vec* front,
          Vec* rear) {
    *front = {x0.x + tau * (x1.x - x0.x), x0.y + tau * (x1.y - x0.y)};
    const Vec h0 = heading(a0), h1 = heading(a1);
    Vec h = {h0.x * (1.0 - tau) + h1.x * tau, h0.y * (1.0 - tau) + h1.y * tau};
    const double norm = std::sqrt(h.x * h.x + h.y * h.y);
    const double by = norm > 1e-9 ? norm : 1.0;
    h = {h.x / by, h.y / by};
    *rear = {front->x - length * h.x, front->y - length * h.y};
}

// Is some pursuer-evader pair near a capture? swept (rule 1): the bodies' distance at
// one of the substeps + 1 instants below d_min + 1e-6; point (rule 0): the fronts' now.
// Evaders with skip set (captured already, whose captures count no more) are left out.
int64_t fp_near_capture(const float* now, const float* prev, int64_t n, int64_t m,
                        int64_t rule, double d_min, double length, int64_t substeps,
                        const std::vector<char>& skip) {
    const int64_t v = n + m;
    const double reach = d_min + 1e-6;
    auto xy = [&](const float* f, int64_t i) {
        return Vec{static_cast<double>(f[v + 2 * i]), static_cast<double>(f[v + 2 * i + 1])};
    };
    auto angle = [&](const float* f, int64_t i) { return static_cast<double>(f[4 * v + i]); };
    for (int64_t i = 0; i < n; ++i) {
        for (int64_t j = n; j < v; ++j) {
            if (skip[static_cast<size_t>(j - n)]) continue;
            if (rule == 0) {
                const Vec p = xy(now, i), e = xy(now, j);
                const double dx = p.x - e.x, dy = p.y - e.y;
                if (std::sqrt(dx * dx + dy * dy) < reach) return 1;
                continue;
            }
            for (int64_t k = 0; k <= substeps; ++k) {
                const double tau = static_cast<double>(k) / static_cast<double>(substeps);
                Vec pf, pr, ef, er;
                body(xy(prev, i), angle(prev, i), xy(now, i), angle(now, i), tau, length, &pf,
                     &pr);
                body(xy(prev, j), angle(prev, j), xy(now, j), angle(now, j), tau, length, &ef,
                     &er);
                if (segment_distance(pf, pr, ef, er) < reach) return 1;
            }
        }
    }
    return 0;
}

// ---------------------------------------------------------------- the module
// Each function is called as fp_x(arg, ...) with ints (addresses, counts), floats and,
// for names and change_target, strs; a wrong count or type raises TypeError.

bool args_ok(Py_ssize_t nargs, Py_ssize_t want, const char* name) {
    if (nargs == want) return true;
    PyErr_Format(PyExc_TypeError, "%s takes %zd arguments (%zd given)", name, want, nargs);
    return false;
}

void* as_ptr(PyObject* o) { return o == Py_None ? nullptr : PyLong_AsVoidPtr(o); }

template <typename T>
T* as(PyObject* o) {
    return static_cast<T*>(as_ptr(o));
}

PyObject* done(int64_t result) {
    if (PyErr_Occurred()) return nullptr;
    return PyLong_FromLongLong(result);
}

PyObject* py_abi(PyObject*, PyObject* const*, Py_ssize_t) { return PyLong_FromLong(ABI); }

// names(list of str) -> handle; free_names(handle)
PyObject* py_names(PyObject*, PyObject* const* a, Py_ssize_t n) {
    if (!args_ok(n, 1, "names")) return nullptr;
    PyObject* seq = PySequence_Fast(a[0], "names takes a list of str");
    if (!seq) return nullptr;
    auto* ids = new Names();
    const Py_ssize_t len = PySequence_Fast_GET_SIZE(seq);
    ids->reserve(static_cast<size_t>(len));
    for (Py_ssize_t i = 0; i < len; ++i) {
        Py_ssize_t size;
        const char* text = PyUnicode_AsUTF8AndSize(PySequence_Fast_GET_ITEM(seq, i), &size);
        if (!text) {
            delete ids;
            Py_DECREF(seq);
            return nullptr;
        }
        ids->emplace_back(text, static_cast<size_t>(size));
    }
    Py_DECREF(seq);
    return PyLong_FromVoidPtr(ids);
}

// the free_* functions: delete the object behind a handle made by names/lane_index
template <class T>
PyObject* free_handle(PyObject* const* a, Py_ssize_t n, const char* what) {
    if (!args_ok(n, 1, what)) return nullptr;
    delete as<T>(a[0]);
    if (PyErr_Occurred()) return nullptr;
    Py_RETURN_NONE;
}

PyObject* py_free_names(PyObject*, PyObject* const* a, Py_ssize_t n) {
    return free_handle<Names>(a, n, "free_names");
}

// lane_index(dict of str to int) -> handle; free_lane_index(handle)
PyObject* py_lane_index(PyObject*, PyObject* const* a, Py_ssize_t n) {
    if (!args_ok(n, 1, "lane_index")) return nullptr;
    if (!PyDict_Check(a[0])) {
        PyErr_SetString(PyExc_TypeError, "lane_index takes a dict of str to int");
        return nullptr;
    }
    auto* index = new LaneIndex();
    index->reserve(static_cast<size_t>(PyDict_Size(a[0])));
    PyObject *key, *value;
    Py_ssize_t pos = 0;
    while (PyDict_Next(a[0], &pos, &key, &value)) {
        Py_ssize_t size;
        const char* text = PyUnicode_AsUTF8AndSize(key, &size);
        const long i = text ? PyLong_AsLong(value) : -1;
        if (!text || PyErr_Occurred()) {
            delete index;
            return nullptr;
        }
        (*index)[std::string(text, static_cast<size_t>(size))] = static_cast<int32_t>(i);
    }
    return PyLong_FromVoidPtr(index);
}

PyObject* py_free_lane_index(PyObject*, PyObject* const* a, Py_ssize_t n) {
    return free_handle<LaneIndex>(a, n, "free_lane_index");
}

PyObject* py_lane_counts(PyObject*, PyObject* const* a, Py_ssize_t n) {
    if (!args_ok(n, 4, "lane_counts")) return nullptr;
    return done(fp_lane_counts(as_ptr(a[0]), as<const int64_t>(a[1]), as<int64_t>(a[2]),
                               PyLong_AsLongLong(a[3])));
}

PyObject* py_route_due(PyObject*, PyObject* const* a, Py_ssize_t n) {
    if (!args_ok(n, 5, "route_due")) return nullptr;
    return done(fp_route_due(as_ptr(a[0]), as<const int64_t>(a[1]), PyLong_AsLongLong(a[2]),
                             as<const int64_t>(a[3]), as<int64_t>(a[4])));
}

PyObject* py_change_target(PyObject*, PyObject* const* a, Py_ssize_t n) {
    if (!args_ok(n, 3, "change_target")) return nullptr;
    const char* vehicle = PyUnicode_AsUTF8(a[0]);
    const char* edge = vehicle ? PyUnicode_AsUTF8(a[1]) : nullptr;
    if (!edge) return nullptr;
    return done(fp_change_target(vehicle, edge, as<int64_t>(a[2])));
}

PyObject* py_jam_poll(PyObject*, PyObject* const* a, Py_ssize_t n) {
    if (!args_ok(n, 9, "jam_poll")) return nullptr;
    return done(fp_jam_poll(as_ptr(a[0]), as<const int64_t>(a[1]), PyLong_AsLongLong(a[2]),
                            as<double>(a[3]), PyFloat_AsDouble(a[4]), PyFloat_AsDouble(a[5]),
                            PyFloat_AsDouble(a[6]), PyFloat_AsDouble(a[7]),
                            as<int64_t>(a[8])));
}

PyObject* py_positions(PyObject*, PyObject* const* a, Py_ssize_t n) {
    if (!args_ok(n, 2, "positions")) return nullptr;
    return done(fp_positions(as_ptr(a[0]), as<float>(a[1])));
}

PyObject* py_agents(PyObject*, PyObject* const* a, Py_ssize_t n) {
    if (!args_ok(n, 8, "agents")) return nullptr;
    return done(fp_agents(as_ptr(a[0]), as_ptr(a[1]), as<int32_t>(a[2]), as<uint8_t>(a[3]),
                          as<float>(a[4]), as<const int64_t>(a[5]), PyLong_AsLongLong(a[6]),
                          as<int16_t>(a[7])));
}

PyObject* py_may_capture(PyObject*, PyObject* const* a, Py_ssize_t n) {
    if (!args_ok(n, 5, "may_capture")) return nullptr;
    return done(fp_may_capture(as<const float>(a[0]), as<const float>(a[1]),
                               PyLong_AsLongLong(a[2]), PyLong_AsLongLong(a[3]),
                               PyFloat_AsDouble(a[4])));
}

// track_edges(lane, internal, lane_edge, cur_edge, prev_edge, on_internal): the world's
// per-agent edge bookkeeping after a read (observe.observe's loop, the same steps): for
// each agent i on a lane (lane[i] != -2), on_internal[i] = internal[i] == 1 and, on a
// counted lane (lane[i] >= 0) of another edge than cur_edge[i], prev_edge[i] =
// cur_edge[i] and cur_edge[i] = lane_edge[lane[i]]. The last three are lists (changed
// in place); returns whether some agent is on no lane.
PyObject* py_track_edges(PyObject*, PyObject* const* a, Py_ssize_t n) {
    if (!args_ok(n, 6, "track_edges")) return nullptr;
    const int32_t* lane = as<const int32_t>(a[0]);
    const uint8_t* internal = as<const uint8_t>(a[1]);
    const int32_t* lane_edge = as<const int32_t>(a[2]);
    PyObject *cur = a[3], *prev = a[4], *on_internal = a[5];
    if (PyErr_Occurred()) return nullptr;
    if (!PyList_Check(cur) || !PyList_Check(prev) || !PyList_Check(on_internal)) {
        PyErr_SetString(PyExc_TypeError, "track_edges takes three lists");
        return nullptr;
    }
    const Py_ssize_t v = PyList_GET_SIZE(cur);
    if (PyList_GET_SIZE(prev) != v || PyList_GET_SIZE(on_internal) != v) {
        PyErr_SetString(PyExc_ValueError, "track_edges: lists of different lengths");
        return nullptr;
    }
    bool missing = false;
    for (Py_ssize_t i = 0; i < v; ++i) {
        const int32_t li = lane[i];
        if (li == -2) {
            missing = true;
            continue;
        }
        PyObject* flag = internal[i] == 1 ? Py_True : Py_False;
        Py_INCREF(flag);
        PyList_SetItem(on_internal, i, flag);
        if (li < 0) continue;
        const long edge = lane_edge[li];
        PyObject* now = PyList_GET_ITEM(cur, i);
        const long was = PyLong_AsLong(now);
        if (was == -1 && PyErr_Occurred()) return nullptr;
        if (edge != was) {
            PyObject* fresh = PyLong_FromLong(edge);
            if (!fresh) return nullptr;
            Py_INCREF(now);
            PyList_SetItem(prev, i, now);
            PyList_SetItem(cur, i, fresh);
        }
    }
    return PyBool_FromLong(missing);
}

// target_distances(fields, n, m, targets): observe.target_distances on one read's agent
// fields (float32, the frame's layout): the distance from each pursuer i to evader
// targets[i], as a list of floats (the same double arithmetic).
PyObject* py_target_distances(PyObject*, PyObject* const* a, Py_ssize_t n_args) {
    if (!args_ok(n_args, 4, "target_distances")) return nullptr;
    const float* f = as<const float>(a[0]);
    const long long n = PyLong_AsLongLong(a[1]), m = PyLong_AsLongLong(a[2]);
    if (PyErr_Occurred()) return nullptr;
    PyObject* targets = a[3];
    if (!PyList_Check(targets) || PyList_GET_SIZE(targets) != n) {
        PyErr_SetString(PyExc_ValueError, "target_distances: one target per pursuer");
        return nullptr;
    }
    const long long v = n + m;
    PyObject* out = PyList_New(static_cast<Py_ssize_t>(n));
    if (!out) return nullptr;
    for (long long i = 0; i < n; ++i) {
        const long long t = PyLong_AsLongLong(PyList_GET_ITEM(targets, i));
        if ((t == -1 && PyErr_Occurred()) || t < 0 || t >= m) {
            if (!PyErr_Occurred()) PyErr_SetString(PyExc_IndexError, "target out of range");
            Py_DECREF(out);
            return nullptr;
        }
        const double px = f[v + 2 * i], py = f[v + 2 * i + 1];
        const double ex = f[v + 2 * (n + t)], ey = f[v + 2 * (n + t) + 1];
        const double dx = px - ex, dy = py - ey;
        PyList_SET_ITEM(out, i, PyFloat_FromDouble(std::sqrt(dx * dx + dy * dy)));
    }
    return out;
}

// near_capture(now, prev, n, m, rule, d_min, length, substeps, captured): captured is
// a list of m truth values (evaders to leave out).
PyObject* py_near_capture(PyObject*, PyObject* const* a, Py_ssize_t n) {
    if (!args_ok(n, 9, "near_capture")) return nullptr;
    const long long m = PyLong_AsLongLong(a[3]);
    if (PyErr_Occurred()) return nullptr;
    if (!PyList_Check(a[8]) || PyList_GET_SIZE(a[8]) != m) {
        PyErr_SetString(PyExc_ValueError, "near_capture: one captured flag per evader");
        return nullptr;
    }
    std::vector<char> skip(static_cast<size_t>(m));
    for (long long j = 0; j < m; ++j) {
        const int truth = PyObject_IsTrue(PyList_GET_ITEM(a[8], j));
        if (truth < 0) return nullptr;
        skip[static_cast<size_t>(j)] = static_cast<char>(truth);
    }
    return done(fp_near_capture(as<const float>(a[0]), as<const float>(a[1]),
                                PyLong_AsLongLong(a[2]), m, PyLong_AsLongLong(a[4]),
                                PyFloat_AsDouble(a[5]), PyFloat_AsDouble(a[6]),
                                PyLong_AsLongLong(a[7]), skip));
}

#define FP_FUNC(name) {#name, reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)()>(py_##name)), METH_FASTCALL, nullptr}

PyMethodDef methods[] = {
    FP_FUNC(abi),        FP_FUNC(names),         FP_FUNC(free_names),
    FP_FUNC(lane_index), FP_FUNC(free_lane_index), FP_FUNC(lane_counts),
    FP_FUNC(route_due),  FP_FUNC(change_target), FP_FUNC(jam_poll),
    FP_FUNC(positions),  FP_FUNC(agents),        FP_FUNC(may_capture),
    FP_FUNC(track_edges), FP_FUNC(target_distances), FP_FUNC(near_capture),
    {nullptr, nullptr, 0, nullptr},
};

PyModuleDef module = {PyModuleDef_HEAD_INIT, "_fastpath", nullptr, -1, methods};

}  // namespace

PyMODINIT_FUNC PyInit__fastpath(void) { return PyModule_Create(&module); }
