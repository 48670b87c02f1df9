#include "render/nrrd_volume.h"

#include "render/detail/voxel_file.h"
#include "runtime/input_error.h"

#include <unistd.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <map>
#include <optional>
#include <set>
#include <string_view>
#include <vector>

#include <fmt/format.h>

namespace tessera::render {
namespace {

using detail::FileScalar;

constexpr std::int64_t kMaxHeaderBytes = std::int64_t{16} << 20;
constexpr std::int64_t kReadChunk = 64 << 10;

struct Field {
    std::string value;
    int line = 0;
};

// The header's fields by (lower-case, canonical) name, and where the attached data starts.
struct Header {
    std::map<std::string, Field> fields;
    std::int64_t data_start = -1;  // just after the blank line; -1 if the header ran to EOF
};

// Standard fields that do not change which voxel values are read.
const std::set<std::string>& ignored_fields() {
    static const std::set<std::string> names = {"content",     "space",        "space dimension",
                                                "space units", "space origin", "measurement frame",
                                                "kinds",       "centers",      "centerings",
                                                "labels",      "units",        "axis mins",
                                                "axismins",    "axis maxs",    "axismaxs",
                                                "thicknesses", "min",          "max",
                                                "old min",     "oldmin",       "old max",
                                                "oldmax",      "sample units", "sampleunits",
                                                "number",      "block size",   "blocksize"};
    return names;
}

std::string canonical_field(std::string name) {
    std::transform(name.begin(), name.end(), name.begin(),
                   [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    if (name == "datafile") return "data file";
    if (name == "byteskip") return "byte skip";
    if (name == "lineskip") return "line skip";
    return name;
}

std::string_view trim(std::string_view s) {
    while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
    while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
    return s;
}

std::vector<std::string> split_words(std::string_view s) {
    std::vector<std::string> words;
    std::size_t i = 0;
    while (i < s.size()) {
        while (i < s.size() && (s[i] == ' ' || s[i] == '\t')) ++i;
        std::size_t j = i;
        while (j < s.size() && s[j] != ' ' && s[j] != '\t') ++j;
        if (j > i) words.emplace_back(s.substr(i, j - i));
        i = j;
    }
    return words;
}

template <typename T>
std::optional<T> parse_number(std::string_view s) {
    T value{};
    auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), value);
    if (ec != std::errc() || end != s.data() + s.size()) return std::nullopt;
    return value;
}

std::optional<FileScalar> parse_type(const std::string& name) {
    static const std::map<std::string, FileScalar> types = {
        {"signed char", FileScalar::Int8},
        {"int8", FileScalar::Int8},
        {"int8_t", FileScalar::Int8},
        {"uchar", FileScalar::UInt8},
        {"unsigned char", FileScalar::UInt8},
        {"uint8", FileScalar::UInt8},
        {"uint8_t", FileScalar::UInt8},
        {"short", FileScalar::Int16},
        {"short int", FileScalar::Int16},
        {"signed short", FileScalar::Int16},
        {"signed short int", FileScalar::Int16},
        {"int16", FileScalar::Int16},
        {"int16_t", FileScalar::Int16},
        {"ushort", FileScalar::UInt16},
        {"unsigned short", FileScalar::UInt16},
        {"unsigned short int", FileScalar::UInt16},
        {"uint16", FileScalar::UInt16},
        {"uint16_t", FileScalar::UInt16},
        {"int", FileScalar::Int32},
        {"signed int", FileScalar::Int32},
        {"int32", FileScalar::Int32},
        {"int32_t", FileScalar::Int32},
        {"uint", FileScalar::UInt32},
        {"unsigned int", FileScalar::UInt32},
        {"uint32", FileScalar::UInt32},
        {"uint32_t", FileScalar::UInt32},
        {"float", FileScalar::Float32},
        {"double", FileScalar::Float64}};
    auto it = types.find(name);
    if (it == types.end()) return std::nullopt;
    return it->second;
}

void parse_line(std::string_view line, int line_no, Header& header, const std::string& path) {
    if (line.front() == '#') return;
    std::size_t kv = line.find(":=");
    std::size_t colon = line.find(": ");
    if (kv != std::string_view::npos && (colon == std::string_view::npos || kv < colon)) return;
    if (colon == std::string_view::npos && line.back() == ':') colon = line.size() - 1;
    if (colon == std::string_view::npos) {
        throw InputError(
            fmt::format("{}:{}: \"{}\" is not a header line; expected \"field: value\", "
                        "\"key:=value\" or a # comment",
                        path, line_no, line));
    }
    std::string name = canonical_field(std::string(line.substr(0, colon)));
    if (name != "type" && name != "dimension" && name != "sizes" && name != "endian" &&
        name != "encoding" && name != "spacings" && name != "space directions" &&
        name != "data file" && name != "byte skip" && name != "line skip" &&
        !ignored_fields().count(name)) {
        throw InputError(
            fmt::format("{}:{}: unknown NRRD field \"{}\"; expected a field of the NRRD format "
                        "(type, dimension, sizes, encoding, endian, spacings, space directions, "
                        "data file, ...) or a \"key:=value\" line",
                        path, line_no, name));
    }
    auto [it, inserted] = header.fields.emplace(
        name, Field{std::string(trim(line.substr(std::min(colon + 2, line.size())))), line_no});
    if (!inserted) {
        throw InputError(fmt::format("{}:{}: field \"{}\" appears again (first on line {})", path,
                                     line_no, name, it->second.line));
    }
}

void check_magic(const std::string& text, const std::string& path) {
    if (text.size() < 8 || text.compare(0, 7, "NRRD000") != 0 || text[7] < '1' || text[7] > '5') {
        throw InputError(fmt::format(
            "{}: not an NRRD file: it does not start with the magic \"NRRD0001\"..\"NRRD0005\"",
            path));
    }
}

// Reads header lines up to the blank line that ends them (or EOF, for a detached header).
Header read_header(int fd, const std::string& path) {
    Header header;
    std::string text;
    std::size_t scan = 0;
    int line_no = 0;
    bool eof = false;
    for (;;) {
        std::size_t newline = text.find('\n', scan);
        if (newline == std::string::npos && !eof) {
            if (static_cast<std::int64_t>(text.size()) >= kMaxHeaderBytes) {
                throw InputError(
                    fmt::format("{}: no blank line ends the NRRD header in its first {} bytes",
                                path, kMaxHeaderBytes));
            }
            std::size_t old = text.size();
            text.resize(old + kReadChunk);
            ssize_t n = ::pread(fd, text.data() + old, kReadChunk, static_cast<off_t>(old));
            text.resize(old + static_cast<std::size_t>(std::max<ssize_t>(n, 0)));
            eof = n <= 0;
            if (line_no == 0) check_magic(text, path);
            continue;
        }
        const bool last = newline == std::string::npos;
        if (last && scan == text.size()) break;
        std::size_t end = last ? text.size() : newline;
        std::string_view line(text.data() + scan, end - scan);
        if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
        scan = end + 1;
        if (++line_no > 1) {
            if (line.empty()) {
                header.data_start = static_cast<std::int64_t>(scan);
                break;
            }
            parse_line(line, line_no, header, path);
        }
        if (last) break;
    }
    return header;
}

// The header's fields, interpreted.
class HeaderReader {
  public:
    HeaderReader(const Header& header, const std::string& path) : header_(header), path_(path) {}

    const Field* find(const std::string& name) const {
        auto it = header_.fields.find(name);
        return it == header_.fields.end() ? nullptr : &it->second;
    }
    const Field& require(const std::string& name) const {
        if (const Field* f = find(name)) return *f;
        throw InputError(fmt::format(
            "{}: the NRRD header has no \"{}\" field; it needs type, dimension, sizes and encoding",
            path_, name));
    }
    [[noreturn]] void fail(const Field& f, const std::string& name, const std::string& what) const {
        throw InputError(fmt::format("{}:{}: {} = \"{}\"; {}", path_, f.line, name, f.value, what));
    }
    std::int64_t integer(const std::string& name, std::int64_t min, const std::string& what) const {
        const Field& f = require(name);
        auto v = parse_number<std::int64_t>(f.value);
        if (!v || *v < min) fail(f, name, what);
        return *v;
    }
    const std::string& path() const { return path_; }

  private:
    const Header& header_;
    const std::string& path_;
};

// "(x,y,z)" or "none" per axis.
std::vector<std::optional<std::array<double, 3>>> parse_directions(const HeaderReader& h,
                                                                   const Field& f) {
    std::vector<std::optional<std::array<double, 3>>> dirs;
    std::string_view s = f.value;
    const std::string expect = "expected one \"(x,y,z)\" vector (or \"none\") per axis";
    while (!(s = trim(s)).empty()) {
        if (s.substr(0, 4) == "none") {
            dirs.emplace_back(std::nullopt);
            s.remove_prefix(4);
            continue;
        }
        std::size_t close = s.find(')');
        if (s.front() != '(' || close == std::string_view::npos)
            h.fail(f, "space directions", expect);
        std::array<double, 3> v{};
        std::string_view inner = s.substr(1, close - 1);
        for (int c = 0; c < 3; ++c) {
            std::size_t comma = c < 2 ? inner.find(',') : inner.size();
            auto x = comma == std::string_view::npos
                         ? std::nullopt
                         : parse_number<double>(trim(inner.substr(0, comma)));
            if (!x) h.fail(f, "space directions", expect + " in a 3D space");
            v[static_cast<size_t>(c)] = *x;
            inner.remove_prefix(std::min(comma + 1, inner.size()));
        }
        dirs.emplace_back(v);
        s.remove_prefix(close + 1);
    }
    return dirs;
}

// Spacing from "spacings" or "space directions" (axis-aligned only), else 1.
Vec3 parse_spacing(const HeaderReader& h, std::int64_t dimension) {
    const Field* spacings = h.find("spacings");
    const Field* directions = h.find("space directions");
    const std::int64_t first = dimension - 3;
    Vec3 spacing{1, 1, 1};
    if (spacings && directions) {
        throw InputError(
            fmt::format("{}:{}: both \"spacings\" and \"space directions\" are given; an NRRD "
                        "header may have only one",
                        h.path(), directions->line));
    }
    if (spacings) {
        auto words = split_words(spacings->value);
        if (static_cast<std::int64_t>(words.size()) != dimension) {
            h.fail(*spacings, "spacings", fmt::format("expected {} values", dimension));
        }
        for (int a = 0; a < 3; ++a) {
            auto v = parse_number<double>(words[static_cast<size_t>(first + a)]);
            if (!v || !std::isfinite(*v) || *v <= 0) {
                h.fail(*spacings, "spacings", "expected finite values > 0 for the 3 spatial axes");
            }
            spacing[a] = *v;
        }
    }
    if (directions) {
        auto dirs = parse_directions(h, *directions);
        if (static_cast<std::int64_t>(dirs.size()) != dimension || (first == 1 && dirs[0])) {
            h.fail(*directions, "space directions",
                   fmt::format("expected {} entries{}", dimension,
                               first == 1 ? ", the first \"none\"" : ""));
        }
        for (int a = 0; a < 3; ++a) {
            const auto& d = dirs[static_cast<size_t>(first + a)];
            if (!d) h.fail(*directions, "space directions", "a spatial axis has no direction");
            double norm = std::sqrt((*d)[0] * (*d)[0] + (*d)[1] * (*d)[1] + (*d)[2] * (*d)[2]);
            double off = 0;
            for (int b = 0; b < 3; ++b) {
                if (b != a) off = std::max(off, std::abs((*d)[static_cast<size_t>(b)]));
            }
            // A relative 1e-6 absorbs the rounding noise converters leave in diagonal matrices.
            if (!(norm > 0) || !std::isfinite(norm) || off > 1e-6 * norm) {
                h.fail(*directions, "space directions",
                       fmt::format("axis {} is ({}, {}, {}); only axis-aligned grids are read "
                                   "(each axis along its own space axis, non-zero)",
                                   a, (*d)[0], (*d)[1], (*d)[2]));
            }
            spacing[a] = norm;
        }
    }
    return spacing;
}

// The data file named by a detached header, resolved against the header's directory.
std::string data_file_path(const HeaderReader& h, const Field& f) {
    auto words = split_words(f.value);
    if (f.value.empty() || (!words.empty() && words[0] == "LIST") ||
        f.value.find('%') != std::string::npos) {
        h.fail(f, "data file",
               "only a single data file is read; the LIST and printf-pattern forms (multiple "
               "files) are not supported: concatenate the data into one file");
    }
    std::filesystem::path data(f.value);
    if (data.is_relative()) data = std::filesystem::path(h.path()).parent_path() / data;
    return data.string();
}

// Bytes taken by the first `lines` lines from `offset` on.
std::int64_t skip_lines(int fd, std::int64_t offset, std::int64_t lines,
                        const std::string& source) {
    std::vector<char> chunk(static_cast<size_t>(kReadChunk));
    std::int64_t pos = offset;
    while (lines > 0) {
        ssize_t n = ::pread(fd, chunk.data(), chunk.size(), static_cast<off_t>(pos));
        if (n <= 0) {
            throw InputError(fmt::format("{}: line skip runs past the end of the file", source));
        }
        for (ssize_t i = 0; i < n && lines > 0; ++i) {
            ++pos;
            if (chunk[static_cast<size_t>(i)] == '\n') --lines;
        }
    }
    return pos - offset;
}

// What the header says about the voxels.
struct Format {
    FileScalar type = FileScalar::UInt8;
    VolumeDesc desc;
    bool gzip = false;
    bool big_endian = false;
    std::int64_t line_skip = 0;
    std::int64_t byte_skip = 0;
};

// "dimension" and "sizes": the 3 spatial sizes, or nothing but a size-1 axis before them.
Index3 parse_dims(const HeaderReader& h, std::int64_t& dimension) {
    const std::string accepted = "expected 3 (or 4 with a first axis of size 1)";
    dimension = h.integer("dimension", 1, accepted);
    if (dimension != 3 && dimension != 4) h.fail(h.require("dimension"), "dimension", accepted);
    const Field& f = h.require("sizes");
    std::vector<std::int64_t> sizes;
    for (const std::string& w : split_words(f.value)) {
        auto v = parse_number<std::int64_t>(w);
        if (!v || *v < 1) h.fail(f, "sizes", "expected positive integers");
        sizes.push_back(*v);
    }
    if (static_cast<std::int64_t>(sizes.size()) != dimension) {
        h.fail(f, "sizes", fmt::format("expected {} sizes (dimension)", dimension));
    }
    if (dimension == 4 && sizes[0] != 1) {
        h.fail(f, "sizes",
               "a 4-dimensional NRRD is read only when its first axis has size 1 (one scalar per "
               "voxel); vectors, colours and time series are not supported");
    }
    const auto first = static_cast<std::size_t>(dimension - 3);
    return {sizes[first], sizes[first + 1], sizes[first + 2]};
}

Format parse_format(const HeaderReader& h) {
    Format format;
    const Field& type_field = h.require("type");
    auto type = parse_type(type_field.value);
    if (!type) {
        h.fail(type_field, "type",
               "expected int8, uint8, int16, uint16, int32, uint32, float or double (or a C alias "
               "such as \"unsigned short\"); 64-bit integers and block types are not read");
    }
    format.type = *type;
    std::int64_t dimension = 3;
    format.desc.dims = parse_dims(h, dimension);
    format.desc.spacing = parse_spacing(h, dimension);
    format.desc.type = detail::load_type(*type);
    validate(format.desc, h.path());

    const Field& encoding = h.require("encoding");
    format.gzip = encoding.value == "gzip" || encoding.value == "gz";
    if (!format.gzip && encoding.value != "raw") {
        h.fail(encoding, "encoding",
               "expected raw or gzip (gz); ascii, text, hex and bzip2 are not read: re-save with "
               "\"unu save -e raw\" or \"-e gzip\"");
    }
    if (const Field* e = h.find("endian")) {
        if (e->value != "little" && e->value != "big") {
            h.fail(*e, "endian", "expected little or big");
        }
        format.big_endian = e->value == "big";
    } else if (detail::scalar_size(*type) > 1) {
        throw InputError(
            fmt::format("{}: the NRRD header has no \"endian\" field; it is required for type {}",
                        h.path(), type_field.value));
    }
    if (h.find("line skip"))
        format.line_skip = h.integer("line skip", 0, "expected an integer >= 0");
    if (h.find("byte skip"))
        format.byte_skip = h.integer("byte skip", -1, "expected an integer >= -1");
    if (format.byte_skip == -1 && format.gzip) {
        h.fail(h.require("byte skip"), "byte skip",
               "-1 (data at the end of the file) is only valid with raw encoding");
    }
    return format;
}

}  // namespace

NrrdVolume::NrrdVolume(std::string path) : path_(std::move(path)) {
    detail::UniqueFd header_fd = detail::open_for_reading(path_);
    const Header header = read_header(header_fd.get(), path_);
    const HeaderReader h(header, path_);
    const Format format = parse_format(h);
    desc_ = format.desc;

    // Where the data lies: the data file from its start, or this file after the blank line.
    detail::UniqueFd data_fd;
    std::string source = path_;
    std::int64_t start = 0;
    if (const Field* f = h.find("data file")) {
        std::string data_path = data_file_path(h, *f);
        source = fmt::format("{} (data file of {})", data_path, path_);
        try {
            data_fd = detail::open_for_reading(data_path);
        } catch (const InputError& e) {
            throw InputError(fmt::format("{}:{}: data file: {}", path_, f->line, e.what()));
        }
    } else if (header.data_start < 0) {
        throw InputError(
            fmt::format("{}: the NRRD header has no \"data file\" field and no blank line after "
                        "it, so there is no data",
                        path_));
    } else {
        data_fd = std::move(header_fd);
        start = header.data_start;
    }
    start += skip_lines(data_fd.get(), start, format.line_skip, source);
    const std::int64_t bytes = detail::data_bytes(desc_.dims, format.type, source);
    detail::VoxelLayout layout{desc_.dims, format.type, format.big_endian, 0, std::nullopt};
    if (format.gzip) {
        detail::UniqueFd inflated =
            detail::inflate_to_temp_file(data_fd.get(), start, format.byte_skip, bytes, source);
        file_ = std::make_unique<detail::VoxelFile>(std::move(inflated), source + " (inflated)",
                                                    layout, "skipped bytes");
        return;
    }
    // byte skip -1: the voxels are the file's last bytes (a short file fails the size check).
    const std::int64_t size = detail::file_size(data_fd.get());
    std::int64_t offset = std::max(size - bytes, start);
    // A header's byte skip can be up to 2^63 - 1 (found by review after fuzzing the overflow of
    // NIfTI's vox_offset): an offset past int64 is refused, not wrapped.
    if (format.byte_skip != -1 && __builtin_add_overflow(start, format.byte_skip, &offset)) {
        throw InputError(fmt::format("{}: byte skip {} after a {}-byte header is past 2^63 bytes",
                                     source, format.byte_skip, start));
    }
    layout.offset = offset;
    file_ = std::make_unique<detail::VoxelFile>(std::move(data_fd), source, layout,
                                                "header and skipped bytes");
}

NrrdVolume::~NrrdVolume() = default;

BlockData NrrdVolume::load_block(const BlockExtent& extent) const {
    return file_->load_block(extent);
}

}  // namespace tessera::render
