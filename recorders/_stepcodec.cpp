// An episode's frames as MCAP message records (issue 17): the Step and Background
// messages of each frame (and its policy outputs, serialized by the caller), in
// protobuf's exact bytes, each framed as an MCAP Message record, end to end.
// recorders/stepcodec.py builds and drives it; the rules it follows are those of
// recorders/step_batch.py (proto3 as upb writes it) and of recorders/mcap_writer.py (the
// Message record), and tests/test_stepcodec.py holds its bytes to both.
//
// Python API (METH_FASTCALL, positional):
//   abi() -> int
//   layout() -> tuple of the field numbers it writes (checked against the schema)
//   append(buf, rows, n, frame, part, episode_id, clock0, channels, seqs, policy,
//          capture_tail, room) -> (n, next_part, full)
//     Appends one frame's messages, from message `part` on (0: its Step, 1: its
//     Background where frame.background_xy is not None, 2: its policy outputs where
//     `policy`, their serialized bytes, is not None), each as an MCAP Message record, to
//     the bytearray `buf`, and each one's (channel, log time, offset in buf) to the
//     uint64 array `rows` (n rows so far; room for n + 3 needed). channels: the (step,
//     background, policy) channel ids; seqs: an int64 array of their next sequence
//     numbers, advanced in place; capture_tail(frame) -> bytes: the serialized captures
//     field of a frame that has captures. It stops after the message that takes buf past
//     `room` bytes (full: the chunk closes after it) or at a message it does not encode
//     (a frame array of a dtype or layout it does not read: full is false and next_part
//     < 3, for the caller to encode from there in Python); next_part 3: the frame is
//     written.
#include <Python.h>

#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <string>

namespace {

constexpr int ABI = 1;
constexpr uint64_t NS = 1000000000ull;

// Step, Pursuers, Evaders and Background field numbers (checked by stepcodec.py)
enum { S_EPISODE = 1, S_STEP, S_SIM_TIME, S_PURSUERS, S_EVADERS, S_BV, S_CAPTURES,
       S_TELEPORTS, S_AGENT_TELEPORTS, S_TERMINATED, S_TRUNCATED };
enum { P_LANE = 1, P_POS, P_X, P_Y, P_SPEED, P_ANGLE, P_ACTION, P_REWARD, P_TARGET,
       P_DISTANCE };
enum { E_LANE = 1, E_POS, E_X, E_Y, E_SPEED, E_ANGLE, E_CAPTURED };
enum { B_EPISODE = 1, B_STEP, B_X, B_Y };

// ---- protobuf wire helpers ------------------------------------------------------------
inline int varint_len(uint64_t v) {
    int n = 1;
    while (v >= 0x80) {
        v >>= 7;
        ++n;
    }
    return n;
}

inline void put_varint(std::string& out, uint64_t v) {
    while (v >= 0x80) {
        out.push_back(static_cast<char>((v & 0x7F) | 0x80));
        v >>= 7;
    }
    out.push_back(static_cast<char>(v));
}

inline void put_tag(std::string& out, int number, int wire) {
    put_varint(out, static_cast<uint64_t>(number) << 3 | wire);
}

// a varint field, left out when zero (proto3)
inline void put_nonzero(std::string& out, int number, uint64_t v) {
    if (!v) return;
    put_tag(out, number, 0);
    put_varint(out, v);
}

inline void put_raw(std::string& out, const void* p, size_t n) {
    out.append(static_cast<const char*>(p), n);
}

inline uint64_t zigzag(int64_t v) {
    return (static_cast<uint64_t>(v) << 1) ^ static_cast<uint64_t>(v >> 63);
}

// ---- a frame's array, read through the buffer protocol --------------------------------
enum Kind { FLOAT, INT };

struct Arr {
    PyObject* ref = nullptr;  // (held: the data stays alive while it is read)
    const char* buf = nullptr;
    int ndim = 0;
    char fmt = 0;
    Py_ssize_t n = 0;       // elements
    Py_ssize_t cols = 1;    // last dimension (2-D arrays)
    Py_ssize_t s0 = 0, s1 = 0;

    Arr() = default;
    Arr(const Arr&) = delete;
    Arr& operator=(const Arr&) = delete;
    ~Arr() { Py_XDECREF(ref); }

    // takes the reference `obj`; false with no Python error: not an array of a dtype
    // and layout this codec reads
    bool open(PyObject* obj, Kind kind) {
        ref = obj;
        if (!PyArray_Check(obj)) return false;
        PyArrayObject* a = reinterpret_cast<PyArrayObject*>(obj);
        if (!PyArray_ISNOTSWAPPED(a)) return false;
        const int size = static_cast<int>(PyArray_ITEMSIZE(a));
        bool ok;
        switch (PyArray_TYPE(a)) {
            case NPY_FLOAT: fmt = 'f'; ok = kind == FLOAT && size == 4; break;
            case NPY_DOUBLE: fmt = 'd'; ok = kind == FLOAT && size == 8; break;
            case NPY_BOOL: fmt = '?'; ok = kind == INT && size == 1; break;
            case NPY_BYTE: fmt = 'b'; ok = kind == INT && size == 1; break;
            case NPY_UBYTE: fmt = 'B'; ok = kind == INT && size == 1; break;
            case NPY_SHORT: fmt = 'h'; ok = kind == INT && size == 2; break;
            case NPY_USHORT: fmt = 'H'; ok = kind == INT && size == 2; break;
            case NPY_INT: fmt = 'i'; ok = kind == INT && size == 4; break;
            case NPY_UINT: fmt = 'I'; ok = kind == INT && size == 4; break;
            case NPY_LONG: case NPY_LONGLONG:
                fmt = 'q'; ok = kind == INT && size == 8; break;
            case NPY_ULONG: case NPY_ULONGLONG:
                fmt = 'Q'; ok = kind == INT && size == 8; break;
            default: ok = false;
        }
        if (!ok) return false;
        buf = static_cast<const char*>(PyArray_DATA(a));
        ndim = PyArray_NDIM(a);
        const npy_intp* shape = PyArray_DIMS(a);
        const npy_intp* strides = PyArray_STRIDES(a);
        if (ndim == 1) {
            n = shape[0];
            s0 = strides[0];
        } else if (ndim == 2) {
            cols = shape[1];
            n = shape[0] * cols;
            s0 = strides[0];
            s1 = strides[1];
        } else {
            return false;
        }
        return true;
    }

};

// f(i, value) for each element i of `a` in C order, as T read from the array's own type
template <class T, class F>
void loop(const Arr& a, F&& f) {
    auto read = [](const char* p) {
        T v;
        std::memcpy(&v, p, sizeof(T));
        return v;
    };
    if (a.ndim == 1) {
        const char* p = a.buf;
        for (Py_ssize_t i = 0; i < a.n; ++i, p += a.s0) f(i, read(p));
        return;
    }
    if (a.cols <= 0) return;
    if (a.s1 == static_cast<Py_ssize_t>(sizeof(T)) && a.s0 == a.cols * a.s1) {  // (C order)
        const char* p = a.buf;
        for (Py_ssize_t i = 0; i < a.n; ++i, p += sizeof(T)) f(i, read(p));
        return;
    }
    const Py_ssize_t rows = a.n / a.cols;
    Py_ssize_t i = 0;
    for (Py_ssize_t r = 0; r < rows; ++r) {
        const char* p = a.buf + r * a.s0;
        for (Py_ssize_t c = 0; c < a.cols; ++c, ++i, p += a.s1) f(i, read(p));
    }
}

// f(i, int64 value) over an integer or bool array (bool as 0/1)
template <class F>
void each_int(const Arr& a, F&& f) {
    switch (a.fmt) {
        case '?': loop<uint8_t>(a, [&](Py_ssize_t i, uint8_t v) { f(i, int64_t{v != 0}); }); break;
        case 'b': loop<int8_t>(a, [&](Py_ssize_t i, int8_t v) { f(i, int64_t{v}); }); break;
        case 'B': loop<uint8_t>(a, [&](Py_ssize_t i, uint8_t v) { f(i, int64_t{v}); }); break;
        case 'h': loop<int16_t>(a, [&](Py_ssize_t i, int16_t v) { f(i, int64_t{v}); }); break;
        case 'H': loop<uint16_t>(a, [&](Py_ssize_t i, uint16_t v) { f(i, int64_t{v}); }); break;
        case 'i': loop<int32_t>(a, [&](Py_ssize_t i, int32_t v) { f(i, int64_t{v}); }); break;
        case 'I': loop<uint32_t>(a, [&](Py_ssize_t i, uint32_t v) { f(i, int64_t{v}); }); break;
        default: loop<int64_t>(a, f);  // ('Q' read as numpy casts it to int64)
    }
}

// f(i, float32 value) over a float32 or float64 array
template <class F>
void each_float(const Arr& a, F&& f) {
    if (a.fmt == 'f') {
        loop<float>(a, f);
    } else {
        loop<double>(a, [&](Py_ssize_t i, double v) { f(i, static_cast<float>(v)); });
    }
}

// room for a packed float field of `count` values (empty: left out, nullptr)
char* float_field(std::string& out, int number, Py_ssize_t count) {
    if (count <= 0) return nullptr;
    put_tag(out, number, 2);
    put_varint(out, static_cast<uint64_t>(count) * 4);
    const size_t at = out.size();
    out.resize(at + static_cast<size_t>(count) * 4);
    return &out[at];
}

// a packed float field of all of `a`'s values
void put_floats(std::string& out, int number, const Arr& a) {
    char* p = float_field(out, number, a.n);
    if (p) each_float(a, [&](Py_ssize_t i, float v) { std::memcpy(p + 4 * i, &v, 4); });
}

// two packed float fields, of the x and the y of `a`'s (x, y) pairs
void put_pairs(std::string& out, int number_x, int number_y, const Arr& a) {
    const Py_ssize_t count = a.n / 2;
    if (count <= 0) return;
    float_field(out, number_x, count);
    const size_t x_at = out.size() - static_cast<size_t>(count) * 4;
    float_field(out, number_y, count);
    char* y = &out[out.size() - static_cast<size_t>(count) * 4];
    char* x = &out[x_at];
    each_float(a, [&](Py_ssize_t i, float v) { std::memcpy((i & 1 ? y : x) + 4 * (i >> 1), &v, 4); });
}

// a packed varint field of an array's values mapped by `value` (empty: left out)
template <class Value>
void put_varints(std::string& out, int number, const Arr& a, Value value) {
    if (a.n <= 0) return;
    uint64_t size = 0;
    each_int(a, [&](Py_ssize_t, int64_t v) { size += varint_len(value(v)); });
    put_tag(out, number, 2);
    put_varint(out, size);
    each_int(a, [&](Py_ssize_t, int64_t v) { put_varint(out, value(v)); });
}

inline uint64_t as_sint32(int64_t v) { return zigzag(v); }
inline uint64_t as_int32(int64_t v) { return static_cast<uint64_t>(v); }
inline uint64_t as_bool(int64_t v) { return v != 0; }

void put_message(std::string& out, int number, const std::string& body) {
    put_tag(out, number, 2);
    put_varint(out, body.size());
    out += body;
}

// `sub` cleared, then the fields Pursuers and Evaders share, numbered alike
static_assert(P_LANE == E_LANE && P_POS == E_POS && P_X == E_X && P_Y == E_Y &&
              P_SPEED == E_SPEED && P_ANGLE == E_ANGLE, "Pursuers and Evaders differ");
void put_motion(std::string& sub, const Arr& lane, const Arr& pos, const Arr& xy,
                const Arr& speed, const Arr& angle) {
    sub.clear();
    put_varints(sub, P_LANE, lane, as_sint32);
    put_floats(sub, P_POS, pos);
    put_pairs(sub, P_X, P_Y, xy);
    put_floats(sub, P_SPEED, speed);
    put_floats(sub, P_ANGLE, angle);
}

PyObject* attr(PyObject* o, PyObject* name) { return PyObject_GetAttr(o, name); }

// interned attribute names
enum Name { N_STEP, N_SIM_TIME, N_P_LANE, N_P_POS, N_P_XY, N_P_SPEED, N_P_ANGLE, N_P_ACTION,
            N_P_REWARD, N_P_TARGET, N_P_DISTANCE, N_E_LANE, N_E_POS, N_E_XY, N_E_SPEED,
            N_E_ANGLE, N_E_CAPTURED, N_BV, N_BG, N_CAPTURES, N_TELEPORTS, N_AGENT_TELEPORTS,
            N_TERMINATED, N_TRUNCATED, N_COUNT };
const char* const NAMES[N_COUNT] = {
    "step", "sim_time", "pursuer_lane", "pursuer_pos", "pursuer_xy", "pursuer_speed",
    "pursuer_angle", "pursuer_action", "pursuer_reward", "pursuer_target", "pursuer_distance",
    "evader_lane", "evader_pos", "evader_xy", "evader_speed", "evader_angle", "evader_captured",
    "bv", "background_xy", "captures", "teleports", "agent_teleports", "terminated", "truncated"};
PyObject* g_names[N_COUNT];

// An owned reference, released at scope end.
struct Ref {
    PyObject* p;
    explicit Ref(PyObject* o) : p(o) {}
    Ref(const Ref&) = delete;
    Ref& operator=(const Ref&) = delete;
    ~Ref() { Py_XDECREF(p); }
};

// 1: ok, 0: not this codec's (no error set), -1: Python error
int open_arr(PyObject* frame, Name name, Kind kind, Arr& a) {
    PyObject* o = attr(frame, g_names[name]);
    if (!o) return -1;
    return a.open(o, kind) ? 1 : 0;
}

int get_int(PyObject* frame, Name name, long long& v) {
    Ref o(attr(frame, g_names[name]));
    if (!o.p) return -1;
    Ref i(PyNumber_Index(o.p));
    if (!i.p) return -1;
    v = PyLong_AsLongLong(i.p);
    return (v == -1 && PyErr_Occurred()) ? -1 : 1;
}

int get_bool(PyObject* frame, Name name, bool& v) {
    Ref o(attr(frame, g_names[name]));
    if (!o.p) return -1;
    const int t = PyObject_IsTrue(o.p);
    if (t < 0) return -1;
    v = t != 0;
    return 1;
}

// The Step message of one frame into `out` (cleared first).
int encode_step(PyObject* frame, uint64_t episode_id, PyObject* capture_tail, std::string& out,
                std::string& sub, long long& step) {
    out.clear();
    if (get_int(frame, N_STEP, step) < 0) return -1;
    double sim_time;
    {
        Ref o(attr(frame, g_names[N_SIM_TIME]));
        if (!o.p) return -1;
        sim_time = PyFloat_AsDouble(o.p);
        if (sim_time == -1.0 && PyErr_Occurred()) return -1;
    }
    Arr p_lane, p_pos, p_xy, p_speed, p_angle, p_action, p_reward, p_target, p_dist;
    Arr e_lane, e_pos, e_xy, e_speed, e_angle, e_captured, bv;
    struct { Name name; Kind kind; Arr* arr; } fields[] = {
        {N_P_LANE, INT, &p_lane}, {N_P_POS, FLOAT, &p_pos}, {N_P_XY, FLOAT, &p_xy},
        {N_P_SPEED, FLOAT, &p_speed}, {N_P_ANGLE, FLOAT, &p_angle},
        {N_P_ACTION, INT, &p_action}, {N_P_REWARD, FLOAT, &p_reward},
        {N_P_TARGET, INT, &p_target}, {N_P_DISTANCE, FLOAT, &p_dist},
        {N_E_LANE, INT, &e_lane}, {N_E_POS, FLOAT, &e_pos}, {N_E_XY, FLOAT, &e_xy},
        {N_E_SPEED, FLOAT, &e_speed}, {N_E_ANGLE, FLOAT, &e_angle},
        {N_E_CAPTURED, INT, &e_captured}, {N_BV, INT, &bv}};
    for (auto& f : fields) {
        const int r = open_arr(frame, f.name, f.kind, *f.arr);
        if (r <= 0) return r;
    }
    put_nonzero(out, S_EPISODE, episode_id);
    put_nonzero(out, S_STEP, static_cast<uint64_t>(step));
    uint64_t bits;
    std::memcpy(&bits, &sim_time, 8);
    if (bits) {
        put_tag(out, S_SIM_TIME, 1);
        put_raw(out, &sim_time, 8);
    }
    if ((p_xy.n | e_xy.n) & 1) return 0;  // (an odd number of coordinates: Python's rules)
    put_motion(sub, p_lane, p_pos, p_xy, p_speed, p_angle);
    put_varints(sub, P_ACTION, p_action, as_sint32);
    put_floats(sub, P_REWARD, p_reward);
    put_varints(sub, P_TARGET, p_target, as_sint32);
    put_floats(sub, P_DISTANCE, p_dist);
    put_message(out, S_PURSUERS, sub);
    put_motion(sub, e_lane, e_pos, e_xy, e_speed, e_angle);
    put_varints(sub, E_CAPTURED, e_captured, as_bool);
    put_message(out, S_EVADERS, sub);
    put_varints(out, S_BV, bv, as_int32);
    {
        Ref caps(attr(frame, g_names[N_CAPTURES]));
        if (!caps.p) return -1;
        const int any = PyObject_IsTrue(caps.p);
        if (any < 0) return -1;
        if (any) {
            Ref tail(PyObject_CallOneArg(capture_tail, frame));
            if (!tail.p) return -1;
            char* data;
            Py_ssize_t len;
            if (PyBytes_AsStringAndSize(tail.p, &data, &len) < 0) return -1;
            out.append(data, static_cast<size_t>(len));
        }
    }
    long long teleports, agent_teleports;
    if (get_int(frame, N_TELEPORTS, teleports) < 0) return -1;
    if (get_int(frame, N_AGENT_TELEPORTS, agent_teleports) < 0) return -1;
    put_nonzero(out, S_TELEPORTS, static_cast<uint64_t>(teleports));
    put_nonzero(out, S_AGENT_TELEPORTS, static_cast<uint64_t>(agent_teleports));
    bool terminated, truncated;
    if (get_bool(frame, N_TERMINATED, terminated) < 0) return -1;
    if (get_bool(frame, N_TRUNCATED, truncated) < 0) return -1;
    if (terminated) {
        put_tag(out, S_TERMINATED, 0);
        out.push_back(1);
    }
    if (truncated) {
        put_tag(out, S_TRUNCATED, 0);
        out.push_back(1);
    }
    return 1;
}

// The Background message of one frame (its positions `xy`, (B, 2) or flat).
int encode_background(PyObject* xy_obj, uint64_t episode_id, long long step, std::string& out) {
    out.clear();
    Arr xy;
    Py_INCREF(xy_obj);
    if (!xy.open(xy_obj, FLOAT) || (xy.n & 1)) return 0;
    put_nonzero(out, B_EPISODE, episode_id);
    put_nonzero(out, B_STEP, static_cast<uint64_t>(step));
    put_pairs(out, B_X, B_Y, xy);
    return 1;
}

// An MCAP Message record (opcode 5) around `data`.
void put_record(std::string& out, uint16_t channel, uint32_t seq, uint64_t t, const char* data,
                size_t len) {
    char head[31];
    head[0] = 5;
    const uint64_t length = 22 + len;
    std::memcpy(head + 1, &length, 8);
    std::memcpy(head + 9, &channel, 2);
    std::memcpy(head + 11, &seq, 4);
    std::memcpy(head + 15, &t, 8);
    std::memcpy(head + 23, &t, 8);
    out.append(head, 31);
    out.append(data, len);
}

template <class T>
T* array_of(PyObject* a, Py_ssize_t need, const char* what) {
    // (numpy's C API: its buffer export costs a few hundred ns a call)
    constexpr int type = sizeof(T) == 8 && static_cast<T>(-1) < 0 ? NPY_INT64 : NPY_UINT64;
    PyArrayObject* arr = reinterpret_cast<PyArrayObject*>(a);
    if (!PyArray_Check(a) || PyArray_TYPE(arr) != type || !PyArray_IS_C_CONTIGUOUS(arr) ||
        !PyArray_ISWRITEABLE(arr) || !PyArray_ISNOTSWAPPED(arr)) {
        PyErr_Format(PyExc_TypeError, "append: %s must be a writable contiguous %s array",
                     what, type == NPY_INT64 ? "int64" : "uint64");
        return nullptr;
    }
    if (PyArray_SIZE(arr) < need) {
        PyErr_Format(PyExc_ValueError, "append: %s holds %zd values, needs %zd", what,
                     static_cast<Py_ssize_t>(PyArray_SIZE(arr)), need);
        return nullptr;
    }
    return static_cast<T*>(PyArray_DATA(arr));
}

PyObject* py_append(PyObject*, PyObject* const* a, Py_ssize_t nargs) {
    if (nargs != 12) {
        PyErr_SetString(PyExc_TypeError, "append takes 12 arguments");
        return nullptr;
    }
    PyObject* buf = a[0];
    if (!PyByteArray_CheckExact(buf)) {
        PyErr_SetString(PyExc_TypeError, "append: buf must be a bytearray");
        return nullptr;
    }
    Py_ssize_t messages = PyLong_AsSsize_t(a[2]);
    PyObject* frame = a[3];
    long part = PyLong_AsLong(a[4]);
    const unsigned long long episode_id = PyLong_AsUnsignedLongLong(a[5]);
    const long long clock0 = PyLong_AsLongLong(a[6]);
    if (PyErr_Occurred()) return nullptr;
    if (!PyTuple_Check(a[7]) || PyTuple_GET_SIZE(a[7]) != 3) {
        PyErr_SetString(PyExc_TypeError, "append: channels must be a 3-tuple");
        return nullptr;
    }
    uint16_t channel[3];
    for (int c = 0; c < 3; ++c)
        channel[c] = static_cast<uint16_t>(PyLong_AsLong(PyTuple_GET_ITEM(a[7], c)));
    int64_t* seqs = array_of<int64_t>(a[8], 3, "seqs");
    if (!seqs) return nullptr;
    PyObject* pol = a[9];
    if (pol != Py_None && !PyBytes_Check(pol)) {
        PyErr_SetString(PyExc_TypeError, "append: policy must be bytes or None");
        return nullptr;
    }
    PyObject* capture_tail = a[10];
    const long long room = PyLong_AsLongLong(a[11]);
    if (PyErr_Occurred()) return nullptr;
    uint64_t* rows = array_of<uint64_t>(a[1], 3 * (messages + 3), "rows");
    if (!rows) return nullptr;

    static std::string msg, sub, rec;
    Ref bg(attr(frame, g_names[N_BG]));
    if (!bg.p) return nullptr;
    long long step = 0;
    bool step_known = false;
    bool full = false;
    for (; part < 3 && !full; ++part) {
        int r = 1;
        if (part == 0) {
            r = encode_step(frame, episode_id, capture_tail, msg, sub, step);
            step_known = true;
        } else {
            if (part == 1 && bg.p == Py_None) continue;
            if (part == 2 && pol == Py_None) continue;
            if (!step_known) {
                if (get_int(frame, N_STEP, step) < 0) return nullptr;
                step_known = true;
            }
            if (part == 1) {
                r = encode_background(bg.p, episode_id, step, msg);
            } else {
                msg.assign(PyBytes_AS_STRING(pol), static_cast<size_t>(PyBytes_GET_SIZE(pol)));
            }
        }
        if (r < 0) return nullptr;
        if (r == 0) break;  // (declined: part < 3 and not full)
        const int c = static_cast<int>(part);
        const uint64_t t = static_cast<uint64_t>(clock0 + step) * NS;
        const Py_ssize_t at = PyByteArray_GET_SIZE(buf);
        rec.clear();
        put_record(rec, channel[c], static_cast<uint32_t>(seqs[c]), t, msg.data(), msg.size());
        if (PyByteArray_Resize(buf, at + static_cast<Py_ssize_t>(rec.size())) < 0) return nullptr;
        std::memcpy(PyByteArray_AS_STRING(buf) + at, rec.data(), rec.size());
        rows[3 * messages] = channel[c];
        rows[3 * messages + 1] = t;
        rows[3 * messages + 2] = static_cast<uint64_t>(at);
        ++messages;
        ++seqs[c];
        full = static_cast<long long>(PyByteArray_GET_SIZE(buf)) > room;
    }
    return Py_BuildValue("(nlO)", messages, part, full ? Py_True : Py_False);
}

PyObject* py_abi(PyObject*, PyObject* const*, Py_ssize_t) { return PyLong_FromLong(ABI); }

PyObject* py_layout(PyObject*, PyObject* const*, Py_ssize_t) {
    return Py_BuildValue(
        "((iiiiiiiiiii)(iiiiiiiiii)(iiiiiii)(iiii))", S_EPISODE, S_STEP, S_SIM_TIME, S_PURSUERS,
        S_EVADERS, S_BV, S_CAPTURES, S_TELEPORTS, S_AGENT_TELEPORTS, S_TERMINATED, S_TRUNCATED,
        P_LANE, P_POS, P_X, P_Y, P_SPEED, P_ANGLE, P_ACTION, P_REWARD, P_TARGET, P_DISTANCE,
        E_LANE, E_POS, E_X, E_Y, E_SPEED, E_ANGLE, E_CAPTURED, B_EPISODE, B_STEP, B_X, B_Y);
}

PyMethodDef METHODS[] = {
    {"abi", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)()>(py_abi)), METH_FASTCALL,
     nullptr},
    {"layout", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)()>(py_layout)),
     METH_FASTCALL, nullptr},
    {"append", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)()>(py_append)),
     METH_FASTCALL, nullptr},
    {nullptr, nullptr, 0, nullptr}};

PyModuleDef MODULE = {PyModuleDef_HEAD_INIT, "_stepcodec", nullptr, -1, METHODS};

}  // namespace

PyMODINIT_FUNC PyInit__stepcodec() {
    if (_import_array() < 0) return nullptr;
    for (int n = 0; n < N_COUNT; ++n) {
        g_names[n] = PyUnicode_InternFromString(NAMES[n]);
        if (!g_names[n]) return nullptr;
    }
    return PyModule_Create(&MODULE);
}
