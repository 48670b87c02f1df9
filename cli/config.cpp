#include "cli/config.h"

#include "cli/time_series.h"
#include "cli/transfer_function_file.h"
#include "render/bricked_volume.h"
#include "render/procedural_volume.h"
#include "render/raw_volume.h"
#include "runtime/input_error.h"

#include <toml++/toml.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <regex>
#include <set>

namespace tessera::cli {
namespace {

// Tracks where each value came from and which keys were read, for messages and ReportUnused.
class Reader {
  public:
    Reader(std::string file, std::map<std::string, std::string> overrides)
        : file_(std::move(file)), overrides_(std::move(overrides)) {}

    // "configs/x.toml:12:9" or "--set camera.fov_deg=200".
    std::string where(const std::string& key, const toml::node* node) const {
        auto it = overrides_.find(key);
        if (it != overrides_.end()) return "--set " + it->second;
        if (node && node->source().begin) {
            return fmt::format("{}:{}:{}", file_, node->source().begin.line,
                               node->source().begin.column);
        }
        return file_;
    }

    [[noreturn]] void fail(const std::string& key, const toml::node* node,
                           const std::string& what) const {
        throw InputError(fmt::format("{}: {} {}", where(key, node), key, what));
    }

    void mark(const std::string& key) { used_.insert(key); }

    // Every key in `table` (recursively, as dotted paths under `prefix`) must have been read.
    void report_unused(const toml::table& table, const std::string& prefix) const {
        for (auto&& [k, v] : table) {
            std::string key =
                prefix.empty() ? std::string(k.str()) : prefix + "." + std::string(k.str());
            if (used_.count(key)) continue;
            if (v.is_table() && used_.count(key + ".")) {
                report_unused(*v.as_table(), key);
                continue;
            }
            std::string location = where(key, &v);
            if (!overrides_.count(key) && k.source().begin) {
                location =
                    fmt::format("{}:{}:{}", file_, k.source().begin.line, k.source().begin.column);
            }
            throw InputError(fmt::format(
                "{}: unknown key {}; see docs/config.md for the accepted keys", location, key));
        }
    }

    const std::string& file() const { return file_; }

  private:
    std::string file_;
    std::map<std::string, std::string> overrides_;
    std::set<std::string> used_;
};

const char* type_name(const toml::node& n) {
    switch (n.type()) {
        case toml::node_type::table:
            return "a table";
        case toml::node_type::array:
            return "an array";
        case toml::node_type::string:
            return "a string";
        case toml::node_type::integer:
            return "an integer";
        case toml::node_type::floating_point:
            return "a float";
        case toml::node_type::boolean:
            return "a boolean";
        default:
            return "a date/time";
    }
}

std::string show(const toml::node& n) {
    std::ostringstream out;
    if (auto s = n.as_string()) {
        out << '"' << s->get() << '"';
    } else {
        n.visit([&](auto&& v) { out << v; });
    }
    return out.str();
}

// Section view: reads keys of one table with location-aware errors.
class Section {
  public:
    Section(Reader& reader, const toml::table* table, std::string name)
        : reader_(reader), table_(table), name_(std::move(name)) {
        reader_.mark(name_ + ".");
    }

    bool has(const char* key) const { return table_ && table_->contains(key); }
    const toml::node* node(const char* key) const { return table_ ? table_->get(key) : nullptr; }
    std::string full(const char* key) const { return name_ + "." + key; }

    [[noreturn]] void fail(const char* key, const std::string& what) const {
        reader_.fail(full(key), node(key), what);
    }

    std::optional<double> number(const char* key) {
        const toml::node* n = take(key);
        if (!n) return std::nullopt;
        if (auto i = n->as_integer()) return static_cast<double>(i->get());
        if (auto f = n->as_floating_point()) {
            if (!std::isfinite(f->get()))
                fail(key, fmt::format("= {}; expected a finite number", f->get()));
            return f->get();
        }
        fail(key, fmt::format("= {} is {}; expected a number", show(*n), type_name(*n)));
    }

    std::optional<std::int64_t> integer(const char* key) {
        const toml::node* n = take(key);
        if (!n) return std::nullopt;
        if (auto i = n->as_integer()) return i->get();
        fail(key, fmt::format("= {} is {}; expected an integer", show(*n), type_name(*n)));
    }

    std::optional<bool> boolean(const char* key) {
        const toml::node* n = take(key);
        if (!n) return std::nullopt;
        if (auto b = n->as_boolean()) return b->get();
        fail(key, fmt::format("= {} is {}; expected true or false", show(*n), type_name(*n)));
    }

    std::optional<std::string> string(const char* key) {
        const toml::node* n = take(key);
        if (!n) return std::nullopt;
        if (auto s = n->as_string()) return s->get();
        fail(key, fmt::format("= {} is {}; expected a string", show(*n), type_name(*n)));
    }

    // An array of exactly `count` numbers (count 0: any length).
    std::optional<std::vector<double>> numbers(const char* key, size_t count) {
        const toml::node* n = take(key);
        if (!n) return std::nullopt;
        return numbers_of(key, *n, count);
    }

    std::vector<double> numbers_of(const char* key, const toml::node& n, size_t count) const {
        const toml::array* a = n.as_array();
        if (!a || (count && a->size() != count)) {
            fail(key, fmt::format("= {}; expected an array of {} numbers", show(n),
                                  count ? std::to_string(count) : std::string("some")));
        }
        std::vector<double> out;
        for (const toml::node& e : *a) {
            if (auto i = e.as_integer()) {
                out.push_back(static_cast<double>(i->get()));
            } else if (auto f = e.as_floating_point()) {
                out.push_back(f->get());
            } else {
                fail(key, fmt::format("= {}; element {} is {}; expected numbers", show(n), show(e),
                                      type_name(e)));
            }
        }
        return out;
    }

    const toml::node* take(const char* key) {
        const toml::node* n = node(key);
        if (n) reader_.mark(full(key));
        return n;
    }

    // A nested table; its keys are checked by the Section made over it.
    const toml::table* subtable(const char* key) {
        const toml::node* n = node(key);
        if (!n) return nullptr;
        if (!n->is_table()) fail(key, fmt::format("is {}; expected a table", type_name(*n)));
        return n->as_table();
    }

    Reader& reader() { return reader_; }
    const std::string& name() const { return name_; }

  private:
    Reader& reader_;
    const toml::table* table_;
    std::string name_;
};

render::Index3 positive_ints(Section& s, const char* key, const std::vector<double>& v) {
    render::Index3 out{0, 0, 0};
    for (size_t i = 0; i < v.size(); ++i) {
        if (v[i] != std::floor(v[i]) || v[i] < 1 || v[i] > 1e12) {
            s.fail(key, fmt::format("= [{}]; expected positive integers", fmt::join(v, ", ")));
        }
        out[i] = static_cast<std::int64_t>(v[i]);
    }
    return out;
}

std::string resolve(const std::string& path, const std::string& base_dir, bool from_override) {
    std::filesystem::path p(path);
    if (p.is_absolute() || from_override) return p.string();
    return (std::filesystem::path(base_dir) / p).lexically_normal().string();
}

const toml::table* section_table(Reader& reader, const toml::table& root, const char* name) {
    const toml::node* n = root.get(name);
    if (!n) return nullptr;
    if (!n->is_table())
        reader.fail(name, n, fmt::format("is {}; expected a table [{}]", type_name(*n), name));
    return n->as_table();
}

// The dims and type a volume's keys or name give (raw and procedural volumes).
struct VolumeShape {
    std::optional<render::Index3> dims;
    std::optional<render::ScalarType> type;
};

// volume.path (with its format) or volume.procedural.
VolumeShape read_volume_source(Section& s, Reader& r, VolumeConfig& v, const std::string& dir,
                               const std::map<std::string, std::string>& overrides) {
    std::optional<render::Index3> dims;
    std::optional<render::ScalarType> type;
    if (s.has("procedural")) {
        if (v.step) {
            s.fail("procedural",
                   "has no time steps; --timesteps needs volume.path with a "
                   "time-step field (e.g. data/t_%04d.raw)");
        }
        v.procedural = true;
        Section p(r, s.subtable("procedural"), "volume.procedural");
        if (auto d = p.numbers("dims", 3)) dims = positive_ints(p, "dims", *d);
        if (auto t = p.string("type")) {
            type = render::parse_scalar_type(*t);
            if (!type)
                p.fail("type", fmt::format("= \"{}\"; expected uint8, uint16 or float32", *t));
        }
        if (!dims) dims = render::Index3{256, 256, 256};
        if (!type) type = render::ScalarType::UInt8;
    } else {
        v.path = resolve(*s.string("path"), dir, overrides.count("volume.path") > 0);
        // A time series: the step field takes the step being read (cli/time_series.h).
        if (has_step_field(v.path)) {
            if (!v.step) {
                s.fail("path", fmt::format("= \"{}\" has a time-step field; render its steps with "
                                           "--timesteps A:B[:S]",
                                           v.path));
            }
            v.path_pattern = v.path;
            v.path = with_step(v.path, *v.step);
        } else if (v.step) {
            s.fail("path", fmt::format("= \"{}\" has no time-step field; --timesteps needs one "
                                       "(a printf field: %d, %4d or %04d, e.g. data/t_%04d.raw)",
                                       v.path));
        }
        if (auto f = s.string("format")) {
            auto parsed = parse_volume_format(*f);
            if (!parsed) {
                s.fail("format",
                       fmt::format("= \"{}\"; expected \"raw\", \"nrrd\", \"nifti\", \"hdf5\" or "
                                   "\"bricked\"",
                                   *f));
            }
            v.format = *parsed;
        } else if (auto from_name = format_from_path(v.path)) {
            v.format = *from_name;
        } else {
            s.fail(
                "path",
                fmt::format("= \"{}\": the format is not clear from the name (.raw, .nrrd, .nhdr, "
                            ".nii, .nii.gz, .h5, .hdf5, .tsb); set volume.format",
                            v.path));
        }
        if (v.format == VolumeFormat::Raw) {
            if (auto name = render::parse_raw_name(v.path)) {
                dims = name->dims;
                type = name->type;
            }
        }
    }
    return {dims, type};
}

// volume.format misuse, volume.dataset and volume.mode.
void read_volume_options(Section& s, VolumeConfig& v) {
    if (v.procedural && s.has("format"))
        s.fail("format", "applies to volume files only; remove it or use volume.path");
    if (auto d = s.string("dataset")) {
        if (v.procedural || v.format != VolumeFormat::Hdf5) {
            s.fail(
                "dataset",
                fmt::format("= \"{}\" applies to HDF5 files only (volume.format = \"hdf5\")", *d));
        }
        v.dataset = *d;
    }
    if (auto m = s.string("mode")) {
        if (*m != "in-situ" && *m != "offline") {
            s.fail("mode",
                   fmt::format("= \"{}\"; expected \"in-situ\" (load every block, then render) or "
                               "\"offline\" (load blocks on demand while rendering)",
                               *m));
        }
        v.offline = *m == "offline";
    }
}

// A volume whose file header says dims, type and spacing: opened now.
void open_header_volume(Section& s, VolumeConfig& v) {
    // The header says dims and type; a second source of truth is refused. volume.spacing is
    // taken where the file has none, accepted where it agrees, refused where it differs.
    for (const char* key : {"dims", "type", "header_bytes", "endian"}) {
        if (s.has(key)) {
            s.fail(key, fmt::format("is read from the {} file's header; remove it",
                                    to_string(v.format)));
        }
    }
    if (v.format == VolumeFormat::Hdf5 && v.dataset.empty()) {
        s.fail("path",
               fmt::format("= \"{}\" is an HDF5 file: set volume.dataset to the 3D dataset's path "
                           "(e.g. \"/volume\")",
                           v.path));
    }
    v.file = open_volume_file(v.format, v.path, v.dataset);
    v.desc = v.file->desc();
    if (auto sp = s.numbers("spacing", 3)) {
        const render::Vec3 given{(*sp)[0], (*sp)[1], (*sp)[2]};
        for (int a = 0; a < 3; ++a) {
            if (!(given[a] > 0 && std::isfinite(given[a])))
                s.fail("spacing",
                       fmt::format("= [{}]; expected finite values > 0", fmt::join(*sp, ", ")));
        }
        const render::Vec3 file = v.desc.spacing;
        if (!v.file->has_spacing()) {
            v.file = with_spacing(v.file, given);
            v.desc = v.file->desc();
        } else if (!(file.x == given.x && file.y == given.y && file.z == given.z)) {
            s.fail("spacing",
                   fmt::format("= [{}, {}, {}] differs from the spacing {} x {} x {} in {}'s "
                               "header; remove the key or make them agree",
                               given.x, given.y, given.z, file.x, file.y, file.z, v.path));
        }
    }
}

// A raw or procedural volume: dims, type, spacing and (raw) header_bytes and endian.
void read_raw_layout(Section& s, Reader& r, VolumeConfig& v, VolumeShape shape) {
    auto& dims = shape.dims;
    auto& type = shape.type;
    if (auto d = s.numbers("dims", 3)) dims = positive_ints(s, "dims", *d);
    if (auto t = s.string("type")) {
        type = render::parse_scalar_type(*t);
        if (!type) s.fail("type", fmt::format("= \"{}\"; expected uint8, uint16 or float32", *t));
    }
    if (!dims || !type) {
        throw InputError(fmt::format(
            "{}: volume.path = \"{}\" does not name its dims and type (name_XxYxZ_type.raw); set "
            "volume.dims and volume.type",
            r.where("volume.path", s.node("path")), v.path));
    }
    v.desc.dims = *dims;
    v.desc.type = *type;
    if (auto sp = s.numbers("spacing", 3)) {
        for (int a = 0; a < 3; ++a) {
            if (!((*sp)[size_t(a)] > 0) || !std::isfinite((*sp)[size_t(a)])) {
                s.fail("spacing",
                       fmt::format("= [{}]; expected finite values > 0", fmt::join(*sp, ", ")));
            }
            v.desc.spacing[a] = (*sp)[size_t(a)];
        }
    }
    if (v.procedural && (s.has("header_bytes") || s.has("endian"))) {
        s.fail(s.has("header_bytes") ? "header_bytes" : "endian",
               "applies to volume files only; remove it or use volume.path");
    }
    if (auto h = s.integer("header_bytes")) {
        if (*h < 0) s.fail("header_bytes", fmt::format("= {}; expected an integer >= 0", *h));
        v.header_bytes = *h;
    }
    if (auto e = s.string("endian")) {
        if (*e != "little" && *e != "big")
            s.fail("endian", fmt::format("= \"{}\"; expected \"little\" or \"big\"", *e));
        v.big_endian = *e == "big";
    }
    for (int a = 0; a < 3; ++a) {
        if (v.desc.dims[a] < 2) {
            s.fail("dims", fmt::format("= [{}, {}, {}]; expected at least 2 voxels per axis",
                                       v.desc.dims[0], v.desc.dims[1], v.desc.dims[2]));
        }
    }
}

void read_volume(Config& c, Reader& r, const toml::table& root, const std::string& dir,
                 const std::map<std::string, std::string>& overrides) {
    Section s(r, section_table(r, root, "volume"), "volume");
    const bool has_path = s.has("path"), has_proc = s.has("procedural");
    if (has_path == has_proc) {
        throw InputError(fmt::format("{}: [volume] needs exactly one of path or procedural; got {}",
                                     r.where("volume", s.node(has_path ? "path" : "procedural")),
                                     has_path ? "both" : "neither"));
    }
    VolumeConfig& v = c.volume;
    const VolumeShape shape = read_volume_source(s, r, v, dir, overrides);
    read_volume_options(s, v);
    if (!v.procedural && v.format != VolumeFormat::Raw) {
        open_header_volume(s, v);
    } else {
        read_raw_layout(s, r, v, shape);
    }
}

void read_transfer_function(Config& c, Reader& r, const toml::table& root, const std::string& dir,
                            const std::map<std::string, std::string>& overrides) {
    Section s(r, section_table(r, root, "transfer_function"), "transfer_function");
    const int sources =
        int(s.has("file")) + int(s.has("points")) + int(s.has("color") || s.has("opacity"));
    if (sources != 1) {
        throw InputError(fmt::format(
            "{}: [transfer_function] needs exactly one of file, points, or color + opacity; got {}",
            r.where("transfer_function", nullptr), sources == 0 ? "none" : "several"));
    }
    render::TransferFunction& tf = c.transfer_function;
    if (auto file = s.string("file")) {
        c.transfer_function_file =
            resolve(*file, dir, overrides.count("transfer_function.file") > 0);
        tf = read_transfer_function_file(c.transfer_function_file);
    } else if (const toml::node* pts = s.take("points")) {
        const toml::array* a = pts->as_array();
        if (!a || a->empty()) s.fail("points", "expected an array of [x, r, g, b, alpha] arrays");
        for (const toml::node& p : *a) {
            std::vector<double> q = s.numbers_of("points", p, 5);
            tf.color.push_back({q[0], q[1], q[2], q[3]});
            tf.opacity.push_back({q[0], q[4]});
        }
    } else {
        const toml::node* col = s.take("color");
        const toml::node* op = s.take("opacity");
        if (!col || !op)
            s.fail(col ? "opacity" : "color", "is missing; color and opacity go together");
        if (!col->is_array() || !op->is_array())
            s.fail("color", "and opacity must be arrays of arrays");
        for (const toml::node& p : *col->as_array()) {
            std::vector<double> q = s.numbers_of("color", p, 4);
            tf.color.push_back({q[0], q[1], q[2], q[3]});
        }
        for (const toml::node& p : *op->as_array()) {
            std::vector<double> q = s.numbers_of("opacity", p, 2);
            tf.opacity.push_back({q[0], q[1]});
        }
    }
    if (auto u = s.number("unit_distance")) tf.unit_distance = *u;
    render::validate(tf,
                     r.where("transfer_function", s.node("unit_distance")) + ": transfer_function");
}

render::Vec3 vec3(Section& s, const char* key, const std::vector<double>& v) {
    return {v[0], v[1], v[2]};
}

void read_camera(Config& c, Reader& r, const toml::table& root) {
    Section s(r, section_table(r, root, "camera"), "camera");
    render::Camera& cam = c.camera;
    if (auto f = s.number("fov_deg")) cam.fov_deg = *f;
    if (!(cam.fov_deg > 0 && cam.fov_deg < 180)) {
        s.fail("fov_deg", fmt::format("= {}; expected a value in (0, 180)", cam.fov_deg));
    }
    const double fov = cam.fov_deg;
    cam = render::framing_camera(c.volume.desc.world_extent(), fov);
    if (auto p = s.numbers("position", 3)) cam.position = vec3(s, "position", *p);
    if (auto p = s.numbers("look_at", 3)) cam.look_at = vec3(s, "look_at", *p);
    if (auto p = s.numbers("up", 3)) cam.up = vec3(s, "up", *p);
    render::validate(cam, r.where("camera", s.node("position")) + ": camera");
    if (const toml::table* o = s.subtable("orbit")) {
        Section os(r, o, "camera.orbit");
        render::Orbit orbit;
        orbit.axis = cam.up;
        if (auto f = os.integer("frames")) {
            if (*f < 1 || *f > 1000000)
                os.fail("frames", fmt::format("= {}; expected an integer in [1, 1000000]", *f));
            orbit.frames = static_cast<int>(*f);
        }
        if (auto el = os.number("elevation_deg")) {
            if (!(*el > -90 && *el < 90))
                os.fail("elevation_deg", fmt::format("= {}; expected a value in (-90, 90)", *el));
            orbit.elevation_deg = *el;
        }
        if (auto a = os.numbers("axis", 3)) {
            orbit.axis = vec3(os, "axis", *a);
            const double n = render::length(orbit.axis);
            if (!(n > 0) || !std::isfinite(n)) {
                os.fail("axis", fmt::format("= [{}]; expected a finite non-zero vector",
                                            fmt::join(*a, ", ")));
            }
        }
        render::validate_orbit_cameras(cam, orbit,
                                       r.where("camera.orbit", s.node("orbit")) + ": camera.orbit");
        c.orbit = orbit;
    }
}

void read_image(Config& c, Reader& r, const toml::table& root) {
    Section s(r, section_table(r, root, "image"), "image");
    for (auto [key, target] : {std::pair{"width", &c.width}, std::pair{"height", &c.height}}) {
        if (auto v = s.integer(key)) {
            if (*v < 1 || *v > 65536)
                s.fail(key, fmt::format("= {}; expected an integer in [1, 65536]", *v));
            *target = static_cast<int>(*v);
        }
    }
    if (auto bg = s.numbers("background", 3)) {
        for (size_t i = 0; i < 3; ++i) {
            if (!((*bg)[i] >= 0 && (*bg)[i] <= 1)) {
                s.fail("background", fmt::format("= [{}]; expected three values in [0, 1]",
                                                 fmt::join(*bg, ", ")));
            }
            c.background[i] = static_cast<float>((*bg)[i]);
        }
    }
}

std::int64_t parse_bytes(Section& s, const char* key, const toml::node& n);

void read_decomposition(Config& c, Reader& r, const toml::table& root) {
    Section s(r, section_table(r, root, "decomposition"), "decomposition");
    if (auto b = s.numbers("block_size", 3)) {
        c.block_size = positive_ints(s, "block_size", *b);
        c.block_size_set = true;
    } else if (auto* bricked = dynamic_cast<const render::BrickedVolume*>(c.volume.file.get())) {
        c.block_size = bricked->block_size();  // one read per block, ranges from the header
    }
    if (auto t = s.numbers("tile_size", 2)) {
        for (size_t i = 0; i < 2; ++i) {
            double v = (*t)[i];
            if (v != std::floor(v) || v < 1 || v > 65536) {
                s.fail("tile_size", fmt::format("= [{}]; expected two integers in [1, 65536]",
                                                fmt::join(*t, ", ")));
            }
        }
        c.tile_width = static_cast<int>((*t)[0]);
        c.tile_height = static_cast<int>((*t)[1]);
    }
    if (auto d = s.string("distribution")) {
        auto parsed = composite::parse_distribution(*d);
        if (!parsed)
            s.fail("distribution",
                   fmt::format("= \"{}\"; expected \"contiguous\" or \"round-robin\"", *d));
        c.distribution = *parsed;
    }
    if (const toml::node* n = s.take("replication")) {
        if (auto str = n->as_string(); str && str->get() == "auto") {
            c.replication = 0;
        } else if (auto i = n->as_integer(); i && i->get() >= 1 && i->get() <= 1 << 20) {
            c.replication = static_cast<int>(i->get());
        } else {
            s.fail("replication", fmt::format("= {}; expected \"auto\" or an integer in [1, "
                                              "1048576] (ranks that hold each block)",
                                              show(*n)));
        }
        if (c.replication > 1 && c.distribution != composite::Distribution::Contiguous) {
            s.fail("replication",
                   fmt::format("= {} needs distribution = \"contiguous\" (replicas are the owner "
                               "runs next to a rank's own on the Morton curve)",
                               show(*n)));
        }
    }
    if (const toml::node* n = s.take("replication_memory")) {
        c.replication_memory = parse_bytes(s, "replication_memory", *n);
    }
    if (auto v = s.boolean("balance")) c.balance = *v;
    if (auto v = s.boolean("balance_feedback")) c.balance_feedback = *v;
    if (auto v = s.boolean("tile_stealing")) c.tile_stealing = *v;
    if (auto v = s.boolean("split_heavy_tiles")) c.split_heavy_tiles = *v;
    if (auto v = s.boolean("node_shared_blocks")) c.node_shared_blocks = *v;
}

void read_render(Config& c, Reader& r, const toml::table& root) {
    Section s(r, section_table(r, root, "render"), "render");
    if (auto v = s.number("step")) {
        if (!(*v > 0 && *v <= 100))
            s.fail("step", fmt::format("= {}; expected a value in (0, 100] voxels", *v));
        c.step_voxels = *v;
    }
    if (auto v = s.number("termination_alpha")) {
        if (!(*v > 0 && *v <= 1))
            s.fail("termination_alpha",
                   fmt::format("= {}; expected a value in (0, 1] (1 disables)", *v));
        c.termination_alpha = *v;
    }
    if (auto v = s.number("opacity_threshold")) {
        if (!(*v > 0 && *v <= 1))
            s.fail("opacity_threshold", fmt::format("= {}; expected a value in (0, 1]", *v));
        c.opacity_threshold = *v;
    }
}

void read_shading(Config& c, Reader& r, const toml::table& root) {
    Section s(r, section_table(r, root, "shading"), "shading");
    render::ShadingModel& m = c.shading;
    if (auto v = s.boolean("enabled")) m.enabled = *v;
    const std::pair<const char*, double*> coefficients[] = {
        {"ambient", &m.ambient}, {"diffuse", &m.diffuse}, {"specular", &m.specular}};
    for (const auto& [key, field] : coefficients) {
        if (auto v = s.number(key)) {
            if (!(*v >= 0 && *v <= 1))
                s.fail(key, fmt::format("= {}; expected a value in [0, 1]", *v));
            *field = *v;
        }
    }
    if (auto v = s.number("specular_power")) {
        if (!(*v >= 0 && *v <= 1000))
            s.fail("specular_power", fmt::format("= {}; expected a value in [0, 1000]", *v));
        m.specular_power = *v;
    }
    if (auto d = s.numbers("light_direction", 3)) {
        const render::Vec3 v = vec3(s, "light_direction", *d);
        if (!(render::length(v) > 0) || !std::isfinite(render::length(v))) {
            s.fail("light_direction",
                   fmt::format("= {}; expected a finite, non-zero direction (the way the light "
                               "travels, in world space; leave it out for a headlight)",
                               v));
        }
        m.light_direction = v;
    }
}

void read_composite(Config& c, Reader& r, const toml::table& root) {
    Section s(r, section_table(r, root, "composite"), "composite");
    if (auto v = s.string("tile_transfer")) {
        if (*v != "one-sided" && *v != "two-sided") {
            s.fail("tile_transfer",
                   fmt::format("= \"{}\"; expected \"one-sided\" or \"two-sided\"", *v));
        }
        c.one_sided_tiles = *v == "one-sided";
    }
    if (auto v = s.string("scheme")) {
        const auto scheme = composite::parse_scheme(*v);
        if (!scheme) {
            s.fail(
                "scheme",
                fmt::format(
                    "= \"{}\"; expected \"task\" (the task-based pipeline), \"bsp-direct-send\" or "
                    "\"bsp-binary-swap\" (the bulk-synchronous baselines)",
                    *v));
        }
        if (*scheme != composite::Scheme::Task && c.volume.offline) {
            s.fail("scheme", fmt::format("= \"{}\" renders in-situ blocks only; set volume.mode = "
                                         "\"in-situ\" or composite.scheme = \"task\"",
                                         *v));
        }
        c.scheme = *scheme;
    }
}

void read_optimize(Config& c, Reader& r, const toml::table& root) {
    Section s(r, section_table(r, root, "optimize"), "optimize");
    if (auto v = s.boolean("empty_blocks")) c.empty_blocks = *v;
    if (auto v = s.boolean("empty_space")) c.empty_space = *v;
    if (auto v = s.boolean("simd")) c.simd = *v;
    if (auto v = s.boolean("opacity_culling")) c.opacity_culling = *v;
    if (auto v = s.boolean("priority")) c.priority = *v;
}

// A byte count: an integer, or a string "<number> <unit>" with unit B, KiB, MiB, GiB or TiB.
std::int64_t parse_bytes(Section& s, const char* key, const toml::node& n) {
    if (auto i = n.as_integer()) {
        if (i->get() < 0)
            s.fail(key, fmt::format("= {}; expected bytes >= 0 (0 = no bound)", i->get()));
        return i->get();
    }
    static const std::regex pattern(R"(^\s*([0-9]+(\.[0-9]+)?)\s*(B|KiB|MiB|GiB|TiB)\s*$)");
    std::smatch m;
    const std::string text = n.as_string() ? n.as_string()->get() : std::string();
    if (!n.as_string() || !std::regex_match(text, m, pattern)) {
        s.fail(key,
               fmt::format(
                   "= {}; expected bytes as an integer or a string like \"256 MiB\" (units B, KiB, "
                   "MiB, GiB, TiB)",
                   show(n)));
    }
    const std::string unit = m[3].str();
    const double scale = unit == "B"     ? 1.0
                         : unit == "KiB" ? 1024.0
                         : unit == "MiB" ? 1048576.0
                         : unit == "GiB" ? 1073741824.0
                                         : 1099511627776.0;
    // strtod, not stod: a number past the double range gives inf (refused below), not a throw.
    const double bytes = std::strtod(m[1].str().c_str(), nullptr) * scale;
    if (bytes > 9.0e18) s.fail(key, fmt::format("= {}; too large", show(n)));
    return static_cast<std::int64_t>(bytes);
}

void read_runtime(Config& c, Reader& r, const toml::table& root) {
    Section s(r, section_table(r, root, "runtime"), "runtime");
    if (auto v = s.integer("threads")) {
        if (*v < 0 || *v > 1024)
            s.fail("threads",
                   fmt::format("= {}; expected an integer in [0, 1024] (0 = all cores)", *v));
        c.threads = static_cast<int>(*v);
    }
    if (auto v = s.integer("io_threads")) {
        if (*v < 0 || *v > 64) {
            s.fail("io_threads",
                   fmt::format("= {}; expected an integer in [0, 64] (0 = reads run on the "
                               "render threads)",
                               *v));
        }
        c.io_threads = static_cast<int>(*v);
    }
    if (const toml::node* n = s.take("max_block_memory")) {
        c.max_block_memory = parse_bytes(s, "max_block_memory", *n);
        if (c.max_block_memory > 0 && c.io_threads == 0) {
            s.fail("max_block_memory",
                   fmt::format("= {} needs runtime.io_threads >= 1 (loads that wait for memory "
                               "must not occupy the render threads)",
                               show(*n)));
        }
        if (c.max_block_memory > 0 && !c.volume.offline) {
            s.fail("max_block_memory",
                   fmt::format("= {} bounds the blocks of volume.mode = \"offline\"; this "
                               "run is in-situ (every block stays in memory)",
                               show(*n)));
        }
    }
}

// Applies "a.b.c=value" to the root table; returns the dotted key.
std::string apply_override(toml::table& root, const std::string& text) {
    const size_t eq = text.find('=');
    if (eq == std::string::npos || eq == 0) {
        throw InputError(
            fmt::format("--set {}: expected section.key=value (value in TOML syntax)", text));
    }
    const std::string key = text.substr(0, eq);
    const std::string value = text.substr(eq + 1);
    toml::table parsed;
    try {
        parsed = toml::parse("v = " + value, "--set " + text);
    } catch (const toml::parse_error& e) {
        throw InputError(fmt::format("--set {}: the value {} is not valid TOML: {}", text, value,
                                     e.description()));
    }
    std::vector<std::string> parts;
    for (size_t start = 0;;) {
        size_t dot = key.find('.', start);
        parts.push_back(key.substr(start, dot - start));
        if (dot == std::string::npos) break;
        start = dot + 1;
    }
    if (parts.size() < 2) {
        throw InputError(
            fmt::format("--set {}: key {} has no section; expected section.key=value", text, key));
    }
    toml::table* table = &root;
    for (size_t i = 0; i + 1 < parts.size(); ++i) {
        toml::node* n = table->get(parts[i]);
        if (!n) {
            table->insert(parts[i], toml::table{});
            n = table->get(parts[i]);
        }
        if (!n->is_table()) {
            throw InputError(fmt::format("--set {}: {} is not a table", text, parts[i]));
        }
        table = n->as_table();
    }
    table->insert_or_assign(parts.back(), std::move(*parsed.get("v")));
    return key;
}

}  // namespace

double Config::step_world() const {
    return step_voxels *
           std::min({volume.desc.spacing.x, volume.desc.spacing.y, volume.desc.spacing.z});
}

Config load_config(const std::string& path, const std::vector<std::string>& overrides,
                   std::optional<std::int64_t> step) {
    if (std::filesystem::is_directory(path)) {
        throw InputError(fmt::format("{}: is a directory; expected a TOML config file", path));
    }
    if (!std::filesystem::exists(path)) {
        throw InputError(fmt::format("{}: config file not found", path));
    }
    if (!std::filesystem::is_regular_file(path)) {  // a FIFO would block the parse forever
        throw InputError(fmt::format(
            "{}: is not a regular file (a FIFO, device or socket); expected a TOML config file",
            path));
    }
    toml::table root;
    try {
        root = toml::parse_file(path);
    } catch (const toml::parse_error& e) {
        throw InputError(fmt::format("{}:{}:{}: {}", path, e.source().begin.line,
                                     e.source().begin.column, e.description()));
    }
    std::map<std::string, std::string> origin;
    for (const std::string& text : overrides) origin[apply_override(root, text)] = text;
    // A --set of one of a section's exclusive sources replaces the file's other ones, so that a
    // config can be pointed at another volume or transfer function (--set cannot remove a key).
    auto replace_sources = [&](const char* section, std::vector<std::vector<const char*>> groups) {
        toml::table* t = root[section].as_table();
        if (!t) return;
        auto set_here = [&](const std::vector<const char*>& g) {
            for (const char* k : g) {
                if (origin.count(std::string(section) + "." + k)) return true;
            }
            return false;
        };
        for (const auto& chosen : groups) {
            if (!set_here(chosen)) continue;
            for (const auto& other : groups) {
                if (&other == &chosen || set_here(other)) continue;
                for (const char* k : other) t->erase(k);
            }
        }
    };
    replace_sources("volume", {{"path"}, {"procedural"}});
    replace_sources("transfer_function", {{"file"}, {"points"}, {"color", "opacity"}});

    Config c;
    c.source = path;
    Reader r(path, origin);
    const std::string dir = std::filesystem::path(path).parent_path().string();
    c.volume.step = step;
    read_volume(c, r, root, dir.empty() ? "." : dir, origin);
    read_transfer_function(c, r, root, dir.empty() ? "." : dir, origin);
    read_camera(c, r, root);
    read_image(c, r, root);
    read_decomposition(c, r, root);
    read_render(c, r, root);
    read_shading(c, r, root);
    read_composite(c, r, root);
    read_optimize(c, r, root);
    read_runtime(c, r, root);
    r.report_unused(root, "");
    return c;
}

std::string to_json(const Config& c) {
    using nlohmann::json;
    auto v3 = [](render::Vec3 v) { return json::array({v.x, v.y, v.z}); };
    json volume;
    if (c.volume.procedural) {
        volume["procedural"] = {{"dims", c.volume.desc.dims},
                                {"type", render::to_string(c.volume.desc.type)}};
    } else {
        volume["path"] = c.volume.path_pattern.empty() ? c.volume.path : c.volume.path_pattern;
        volume["format"] = to_string(c.volume.format);
        if (!c.volume.dataset.empty()) volume["dataset"] = c.volume.dataset;
        volume["dims"] = c.volume.desc.dims;
        volume["type"] = render::to_string(c.volume.desc.type);
        volume["header_bytes"] = c.volume.header_bytes;
        volume["endian"] = c.volume.big_endian ? "big" : "little";
    }
    volume["spacing"] = v3(c.volume.desc.spacing);
    volume["mode"] = c.volume.offline ? "offline" : "in-situ";
    json points = json::array();
    for (const auto& p : c.transfer_function.color) points.push_back({p.x, p.r, p.g, p.b});
    json opacity = json::array();
    for (const auto& p : c.transfer_function.opacity) opacity.push_back({p.x, p.alpha});
    json tf = {{"color", points},
               {"opacity", opacity},
               {"unit_distance", c.transfer_function.unit_distance}};
    if (!c.transfer_function_file.empty()) tf["file"] = c.transfer_function_file;
    json camera = {{"position", v3(c.camera.position)},
                   {"look_at", v3(c.camera.look_at)},
                   {"up", v3(c.camera.up)},
                   {"fov_deg", c.camera.fov_deg}};
    if (c.orbit) {
        camera["orbit"] = {{"frames", c.orbit->frames}, {"axis", v3(c.orbit->axis)}};
        if (c.orbit->elevation_deg) camera["orbit"]["elevation_deg"] = *c.orbit->elevation_deg;
    }
    json shading = {{"enabled", c.shading.enabled},
                    {"ambient", c.shading.ambient},
                    {"diffuse", c.shading.diffuse},
                    {"specular", c.shading.specular},
                    {"specular_power", c.shading.specular_power}};
    if (c.shading.light_direction) shading["light_direction"] = v3(*c.shading.light_direction);
    json out = {
        {"volume", volume},
        {"transfer_function", tf},
        {"camera", camera},
        {"image", {{"width", c.width}, {"height", c.height}, {"background", c.background}}},
        {"decomposition",
         {{"block_size", c.block_size},
          {"tile_size", {c.tile_width, c.tile_height}},
          {"distribution", composite::to_string(c.distribution)},
          {"replication", c.replication == 0 ? json("auto") : json(c.replication)},
          {"replication_memory", c.replication_memory},
          {"balance", c.balance},
          {"balance_feedback", c.balance_feedback},
          {"tile_stealing", c.tile_stealing},
          {"split_heavy_tiles", c.split_heavy_tiles},
          {"node_shared_blocks", c.node_shared_blocks}}},
        {"render",
         {{"step", c.step_voxels},
          {"termination_alpha", c.termination_alpha},
          {"opacity_threshold", c.opacity_threshold}}},
        {"shading", shading},
        {"composite",
         {{"tile_transfer", c.one_sided_tiles ? "one-sided" : "two-sided"},
          {"scheme", std::string(composite::to_string(c.scheme))}}},
        {"optimize",
         {{"empty_blocks", c.empty_blocks},
          {"empty_space", c.empty_space},
          {"simd", c.simd},
          {"opacity_culling", c.opacity_culling},
          {"priority", c.priority}}},
        {"runtime",
         {{"threads", c.threads},
          {"io_threads", c.io_threads},
          {"max_block_memory", c.max_block_memory}}},
    };
    // Paths are bytes, not necessarily UTF-8: invalid sequences become U+FFFD in the JSON
    // (the stats and the debug log) instead of a type_error that failed every render.
    return out.dump(-1, ' ', false, json::error_handler_t::replace);
}

std::shared_ptr<render::VolumeSource> open_volume(const Config& c) {
    if (c.volume.procedural) return std::make_shared<render::ProceduralVolume>(c.volume.desc);
    if (c.volume.file) return c.volume.file;  // opened (and validated) with the config
    return std::make_shared<render::RawVolume>(c.volume.path, c.volume.desc, c.volume.header_bytes,
                                               c.volume.big_endian);
}

composite::FrameSettings frame_settings(const Config& config) {
    composite::FrameSettings s;
    s.width = config.width;
    s.height = config.height;
    s.tile_width = config.tile_width;
    s.tile_height = config.tile_height;
    s.transfer_function = config.transfer_function;
    s.step_world = config.step_world();
    // termination_alpha = 1 means "never stop": a bound no alpha reaches.
    s.termination_alpha =
        static_cast<float>(config.termination_alpha >= 1.0 ? 2.0 : config.termination_alpha);
    s.skip_empty_blocks = config.empty_blocks;
    s.skip_empty_space = config.empty_space;
    s.simd = config.simd;
    s.opacity_culling = config.opacity_culling;
    s.priority = config.priority;
    s.opacity_threshold = static_cast<float>(config.opacity_threshold);
    s.balance = config.balance;
    s.balance_feedback = config.balance_feedback;
    s.tile_stealing = config.tile_stealing;
    s.split_heavy_tiles = config.split_heavy_tiles;
    s.shading = config.shading;
    return s;
}

}  // namespace tessera::cli
