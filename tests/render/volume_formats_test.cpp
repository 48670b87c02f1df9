// NRRD, NIfTI and HDF5 readers: every block of small files written here must hold the file's
// voxels (ghosts included), and every bad file must throw an InputError naming the file and the
// bad value.

#include "render/hdf5_volume.h"
#include "render/nifti_volume.h"
#include "render/nrrd_volume.h"
#include "runtime/input_error.h"

#include <fmt/format.h>
#include <catch2/catch.hpp>

#include <hdf5.h>
#include <nifti1.h>
#include <nifti2.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <optional>
#include <thread>
#include <tuple>
#include <type_traits>
#include <vector>

using namespace tessera;
using namespace tessera::render;
namespace fs = std::filesystem;
using Catch::Contains;

namespace {

using Bytes = std::vector<std::uint8_t>;

// A fresh directory for one test's files, removed with everything in it at the end.
class TempDir {
  public:
    TempDir() {
        static std::atomic<int> counter{0};
        path_ = fs::temp_directory_path() /
                ("tessera_formats_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
        fs::create_directories(path_);
    }
    ~TempDir() { fs::remove_all(path_); }
    std::string file(const std::string& name) const { return (path_ / name).string(); }
    const fs::path& path() const { return path_; }

  private:
    fs::path path_;
};

void write_bytes(const std::string& path, const Bytes& bytes) {
    std::ofstream out(path, std::ios::binary);
    out.write(reinterpret_cast<const char*>(bytes.data()),
              static_cast<std::streamsize>(bytes.size()));
}

Bytes text(const std::string& s) { return Bytes(s.begin(), s.end()); }

Bytes operator+(Bytes a, const Bytes& b) {
    a.insert(a.end(), b.begin(), b.end());
    return a;
}

// A gzip stream (RFC 1952) of `data`.
Bytes gzip(const Bytes& data) {
    z_stream z{};
    REQUIRE(deflateInit2(&z, Z_DEFAULT_COMPRESSION, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY) ==
            Z_OK);
    Bytes out(deflateBound(&z, data.size()));
    z.next_in = const_cast<Bytef*>(data.data());
    z.avail_in = static_cast<uInt>(data.size());
    z.next_out = out.data();
    z.avail_out = static_cast<uInt>(out.size());
    REQUIRE(deflate(&z, Z_FINISH) == Z_STREAM_END);
    out.resize(z.total_out);
    deflateEnd(&z);
    return out;
}

template <typename T>
Bytes encode(const std::vector<T>& values, bool big_endian = false) {
    Bytes bytes(values.size() * sizeof(T));
    for (std::size_t i = 0; i < values.size(); ++i) {
        std::memcpy(&bytes[i * sizeof(T)], &values[i], sizeof(T));
        if (big_endian) std::reverse(&bytes[i * sizeof(T)], &bytes[i * sizeof(T)] + sizeof(T));
    }
    return bytes;
}

// values[g] = f(g) for the global voxel index g = i + nx * (j + ny * k).
template <typename T, typename F>
std::vector<T> make_values(Index3 dims, F f) {
    std::vector<T> values(static_cast<size_t>(dims[0] * dims[1] * dims[2]));
    for (std::size_t g = 0; g < values.size(); ++g)
        values[g] = static_cast<T>(f(static_cast<std::int64_t>(g)));
    return values;
}

template <typename T>
std::vector<float> as_float(const std::vector<T>& values) {
    return std::vector<float>(values.begin(), values.end());
}

template <typename T>
ScalarType scalar_type_of() {
    if (std::is_same_v<T, std::uint8_t>) return ScalarType::UInt8;
    if (std::is_same_v<T, std::uint16_t>) return ScalarType::UInt16;
    return ScalarType::Float32;
}

// Every block of a {3, 4, 2} layout holds expected[] at its voxels, ghosts included.
template <typename T>
void check_blocks(const VolumeSource& volume, Index3 dims, const std::vector<T>& expected) {
    REQUIRE(volume.desc().dims == dims);
    REQUIRE(volume.desc().type == scalar_type_of<T>());
    BlockLayout layout(volume.desc(), {3, 4, 2});
    REQUIRE(layout.num_blocks() > 1);
    for (const BlockExtent& e : layout.extents()) {
        BlockData b = volume.load_block(e);
        const Index3 d = e.voxel_dims();
        REQUIRE(b.type == scalar_type_of<T>());
        REQUIRE(b.storage->size() == static_cast<size_t>(d[0] * d[1] * d[2]) * sizeof(T));
        const auto* v = reinterpret_cast<const T*>(b.data);
        for (std::int64_t k = 0; k < d[2]; ++k)
            for (std::int64_t j = 0; j < d[1]; ++j)
                for (std::int64_t i = 0; i < d[0]; ++i) {
                    auto g = (e.voxel_lo[0] + i) +
                             dims[0] * ((e.voxel_lo[1] + j) + dims[1] * (e.voxel_lo[2] + k));
                    T got = v[i + d[0] * (j + d[1] * k)];
                    if (got != expected[static_cast<size_t>(g)]) {
                        CAPTURE(e.id, i, j, k, g);
                        REQUIRE(got == expected[static_cast<size_t>(g)]);
                    }
                }
    }
}

// The message of the InputError `f` throws (fails the test for no or another exception).
std::string input_error(const std::function<void()>& f) {
    try {
        f();
    } catch (const InputError& e) {
        return e.what();
    } catch (const std::exception& e) {
        FAIL("not an InputError: " << e.what());
    }
    FAIL("no exception");
    return {};
}

const Index3 kDims{9, 7, 5};
const Index3 kDims8{7, 6, 5};  // 210 voxels: distinct uint8 values

std::string sizes_of(Index3 d) { return fmt::format("{} {} {}", d[0], d[1], d[2]); }

std::string nrrd_header(const std::string& type, Index3 dims, const std::string& more) {
    return "NRRD0004\n# a comment\ntype: " + type + "\ndimension: 3\nsizes: " + sizes_of(dims) +
           "\n" + more + "\n";
}

// ---------------------------------------------------------------------------------------------
// NIfTI files written field by field (nifti1.h / nifti2.h structs), optionally big-endian.

struct NiftiSpec {
    std::vector<std::int64_t> dim{3, 9, 7, 5};
    int datatype = DT_UINT16;
    int bitpix = 16;
    std::array<double, 3> pixdim{1, 1, 1};
    double slope = 0;
    double inter = 0;
    bool big_endian = false;
    bool pair = false;  // a .hdr of a .hdr/.img pair: magic "ni1", vox_offset 0
};

// Stores `value` in `field`, byte-reversed if `swap` (memcpy: a swapped float may be a NaN
// pattern, which must not go through a float register).
template <typename T>
void put(T& field, T value, bool swap) {
    std::uint8_t bytes[sizeof(T)];
    std::memcpy(bytes, &value, sizeof(T));
    if (swap) std::reverse(bytes, bytes + sizeof(T));
    std::memcpy(&field, bytes, sizeof(T));
}

Bytes nifti1_header(const NiftiSpec& s) {
    nifti_1_header h{};
    const bool sw = s.big_endian;
    put(h.sizeof_hdr, 348, sw);
    for (std::size_t a = 0; a < 8; ++a) {
        put(h.dim[a], static_cast<short>(a < s.dim.size() ? s.dim[a] : 1), sw);
    }
    put(h.datatype, static_cast<short>(s.datatype), sw);
    put(h.bitpix, static_cast<short>(s.bitpix), sw);
    put(h.pixdim[0], 1.0f, sw);
    for (std::size_t a = 0; a < 3; ++a) put(h.pixdim[a + 1], static_cast<float>(s.pixdim[a]), sw);
    put(h.vox_offset, s.pair ? 0.0f : 352.0f, sw);
    put(h.scl_slope, static_cast<float>(s.slope), sw);
    put(h.scl_inter, static_cast<float>(s.inter), sw);
    std::memcpy(h.magic, s.pair ? "ni1" : "n+1", 4);
    Bytes bytes(sizeof h + (s.pair ? 0 : 4), 0);
    std::memcpy(bytes.data(), &h, sizeof h);
    return bytes;
}

Bytes nifti2_header(const NiftiSpec& s) {
    nifti_2_header h{};
    h.sizeof_hdr = 540;
    std::memcpy(h.magic, "n+2\0\r\n\032\n", 8);
    for (std::size_t a = 0; a < 8; ++a) h.dim[a] = a < s.dim.size() ? s.dim[a] : 1;
    h.datatype = static_cast<std::int16_t>(s.datatype);
    h.bitpix = static_cast<std::int16_t>(s.bitpix);
    h.pixdim[0] = 1;
    for (std::size_t a = 0; a < 3; ++a) h.pixdim[a + 1] = s.pixdim[a];
    h.vox_offset = 544;
    h.scl_slope = s.slope;
    h.scl_inter = s.inter;
    Bytes bytes(sizeof h + 4, 0);
    std::memcpy(bytes.data(), &h, sizeof h);
    return bytes;
}

// ---------------------------------------------------------------------------------------------
// HDF5 files.

struct H5Dataset {
    std::string name;
    hid_t file_type;
    hid_t memory_type;
    std::vector<hsize_t> shape;
    const void* data;
    std::optional<std::vector<double>> spacing;
    bool chunked = false;
};

void write_h5(const std::string& path, const std::vector<H5Dataset>& datasets) {
    hid_t file = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    REQUIRE(file >= 0);
    for (const H5Dataset& d : datasets) {
        hid_t space = H5Screate_simple(static_cast<int>(d.shape.size()), d.shape.data(), nullptr);
        hid_t link = H5Pcreate(H5P_LINK_CREATE);
        H5Pset_create_intermediate_group(link, 1);
        hid_t create = H5Pcreate(H5P_DATASET_CREATE);
        if (d.chunked) {
            std::vector<hsize_t> chunk(d.shape.size(), 2);
            H5Pset_chunk(create, static_cast<int>(chunk.size()), chunk.data());
            H5Pset_deflate(create, 6);
        }
        hid_t set = H5Dcreate2(file, d.name.c_str(), d.file_type, space, link, create, H5P_DEFAULT);
        REQUIRE(set >= 0);
        REQUIRE(H5Dwrite(set, d.memory_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, d.data) >= 0);
        if (d.spacing) {
            const hsize_t n = d.spacing->size();
            hid_t attr_space = H5Screate_simple(1, &n, nullptr);
            hid_t attr =
                H5Acreate2(set, "spacing", H5T_IEEE_F32LE, attr_space, H5P_DEFAULT, H5P_DEFAULT);
            REQUIRE(H5Awrite(attr, H5T_NATIVE_DOUBLE, d.spacing->data()) >= 0);
            H5Aclose(attr);
            H5Sclose(attr_space);
        }
        H5Dclose(set);
        H5Pclose(create);
        H5Pclose(link);
        H5Sclose(space);
    }
    REQUIRE(H5Fclose(file) >= 0);
}

// Shape [nz, ny, nx] of dims (nx, ny, nz).
std::vector<hsize_t> c_shape(Index3 d) {
    return {static_cast<hsize_t>(d[2]), static_cast<hsize_t>(d[1]), static_cast<hsize_t>(d[0])};
}

}  // namespace

// =============================================================================================
// NRRD

TEST_CASE("an attached raw NRRD file is read block by block, ghosts included",
          "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.nrrd");
    auto values = make_values<std::uint8_t>(kDims8, [](auto g) { return g; });
    write_bytes(path, text(nrrd_header("unsigned char", kDims8,
                                       "spacings: 0.5 1 2\n"
                                       "encoding: raw\n"
                                       "kinds: domain domain domain\n"
                                       "my key:=a value: with a colon\n"
                                       "# another comment\n")) +
                          encode(values));
    NrrdVolume volume(path);
    CHECK(volume.name() == path);
    CHECK(volume.desc().spacing.x == 0.5);
    CHECK(volume.desc().spacing.y == 1);
    CHECK(volume.desc().spacing.z == 2);
    check_blocks(volume, kDims8, values);
}

TEST_CASE(
    "a detached NRRD header reads its data file relative to its own directory after line and byte "
    "skips",
    "[render][formats]") {
    TempDir dir;
    fs::create_directories(dir.path() / "data");
    auto values = make_values<std::uint16_t>(kDims, [](auto g) { return g * 101 + 7; });
    write_bytes(dir.file("data/v.raw"), text("first line\nsecond line\nxyz") + encode(values));
    const std::string header =
        "NRRD0005\r\ntype: uint16\r\ndimension: 3\r\nsizes: " + sizes_of(kDims) +
        "\r\n"
        "endian: little\r\n"
        "encoding: raw\r\n"
        "datafile: data/v.raw\r\n"
        "line skip: 2\r\n"
        "byte skip: 3\r\n";
    write_bytes(dir.file("v.nhdr"), text(header));
    NrrdVolume volume(dir.file("v.nhdr"));
    CHECK(volume.desc().spacing.x == 1);
    check_blocks(volume, kDims, values);
}

TEST_CASE("a gzip NRRD file is inflated once and read block by block", "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.nrrd");
    auto values = make_values<float>(kDims, [](auto g) { return g * 0.25 - 20; });
    write_bytes(path, text(nrrd_header("float", kDims,
                                       "space: left-posterior-superior\n"
                                       "space directions: (0.5,0,0) (0, -1.5, 0) (0,0,2)\n"
                                       "space origin: (10,20,30)\n"
                                       "endian: little\n"
                                       "encoding: gzip\n")) +
                          gzip(encode(values)));
    NrrdVolume volume(path);
    CHECK(volume.desc().spacing.x == 0.5);
    CHECK(volume.desc().spacing.y == 1.5);
    CHECK(volume.desc().spacing.z == 2);
    check_blocks(volume, kDims, values);
}

TEST_CASE("gzip data is inflated into an unlinked file in TMPDIR, and an unusable TMPDIR is named",
          "[render][formats]") {
    TempDir dir;
    TempDir tmp;
    const std::string path = dir.file("v.nrrd");
    auto values = make_values<std::uint16_t>(kDims, [](auto g) { return g * 3; });
    write_bytes(path, text(nrrd_header("uint16", kDims, "endian: little\nencoding: gz\n")) +
                          gzip(encode(values)));
    const char* old = std::getenv("TMPDIR");
    const std::string saved = old ? old : "";
    ::setenv("TMPDIR", tmp.path().c_str(), 1);
    {
        NrrdVolume volume(path);
        CHECK(fs::is_empty(tmp.path()));
        check_blocks(volume, kDims, values);
    }
    const std::string missing = tmp.file("no/such/dir");
    ::setenv("TMPDIR", missing.c_str(), 1);
    std::string what = input_error([&] { NrrdVolume v(path); });
    if (old)
        ::setenv("TMPDIR", saved.c_str(), 1);
    else
        ::unsetenv("TMPDIR");
    CHECK_THAT(what, Contains(path) && Contains(missing) && Contains("TMPDIR"));
}

TEST_CASE("big-endian NRRD data is byte-swapped on load", "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.nrrd");
    auto values = make_values<std::uint16_t>(kDims, [](auto g) { return g * 101 + 7; });
    write_bytes(path, text(nrrd_header("ushort", kDims, "endian: big\nencoding: raw\n")) +
                          encode(values, true));
    check_blocks(NrrdVolume(path), kDims, values);
}

TEST_CASE("int8, int16, int32, uint32 and double NRRD data load as float32", "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.nrrd");
    SECTION("int8") {
        const Index3 dims{5, 5, 5};
        auto values = make_values<std::int8_t>(dims, [](auto g) { return g - 100; });
        write_bytes(path,
                    text(nrrd_header("signed char", dims, "encoding: raw\n")) + encode(values));
        check_blocks(NrrdVolume(path), dims, as_float(values));
    }
    SECTION("big-endian int16") {
        auto values = make_values<std::int16_t>(kDims, [](auto g) { return g * 97 - 15000; });
        write_bytes(path, text(nrrd_header("short", kDims, "endian: big\nencoding: raw\n")) +
                              encode(values, true));
        check_blocks(NrrdVolume(path), kDims, as_float(values));
    }
    SECTION("int32 and uint32") {
        auto ints = make_values<std::int32_t>(kDims, [](auto g) { return -g * 70001; });
        write_bytes(path, text(nrrd_header("int32_t", kDims, "endian: little\nencoding: raw\n")) +
                              encode(ints));
        check_blocks(NrrdVolume(path), kDims, as_float(ints));
        auto uints =
            make_values<std::uint32_t>(kDims, [](auto g) { return g * 1000003 + 16777217; });
        write_bytes(path, text(nrrd_header("uint", kDims, "endian: little\nencoding: raw\n")) +
                              encode(uints));
        check_blocks(NrrdVolume(path), kDims, as_float(uints));
    }
    SECTION("detached gzip double with a byte skip inside the inflated data") {
        auto values = make_values<double>(kDims, [](auto g) { return g * 0.1 - 7; });
        write_bytes(dir.file("v.raw.gz"), gzip(text("12345") + encode(values)));
        write_bytes(dir.file("v.nhdr"),
                    text(nrrd_header(
                        "double", kDims,
                        "endian: little\nencoding: gzip\nbyte skip: 5\ndata file: ./v.raw.gz\n")));
        check_blocks(NrrdVolume(dir.file("v.nhdr")), kDims, as_float(values));
    }
}

TEST_CASE(
    "a 4-dimensional NRRD whose first axis has size 1 is read as 3D, and byte skip -1 finds data "
    "at the end",
    "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.nrrd");
    auto values = make_values<std::uint16_t>(kDims, [](auto g) { return g + 1000; });
    write_bytes(path,
                text("NRRD0004\ntype: uint16\ndimension: 4\nsizes: 1 " + sizes_of(kDims) +
                     "\nspacings: nan 1 2 3\nendian: little\nencoding: raw\nbyte skip: -1\n\n") +
                    text("junk before the data") + encode(values));
    NrrdVolume volume(path);
    CHECK(volume.desc().spacing.z == 3);
    check_blocks(volume, kDims, values);
}

TEST_CASE(
    "NRRD data shorter or longer than the header's sizes is rejected naming the file and both "
    "sizes",
    "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.nrrd");
    const Bytes data =
        encode(make_values<std::uint8_t>(kDims8, [](auto g) { return g; }));  // 210 bytes
    const std::string raw = nrrd_header("uint8", kDims8, "encoding: raw\n");
    const std::string gz = nrrd_header("uint8", kDims8, "encoding: gzip\n");
    SECTION("truncated raw data") {
        write_bytes(path, text(raw) + Bytes(data.begin(), data.begin() + 200));
        CHECK_THAT(input_error([&] { NrrdVolume v(path); }),
                   Contains(path) && Contains(std::to_string(raw.size() + 200) + " bytes") &&
                       Contains("expected " + std::to_string(raw.size() + 210)));
    }
    SECTION("raw data longer than the sizes say") {
        write_bytes(path, text(raw) + data + Bytes(7, 0));
        CHECK_THAT(input_error([&] { NrrdVolume v(path); }),
                   Contains(path) && Contains(std::to_string(raw.size() + 217) + " bytes") &&
                       Contains("7x6x5 voxels"));
    }
    SECTION("a truncated gzip stream") {
        Bytes z = gzip(data);
        write_bytes(path, text(gz) + Bytes(z.begin(),
                                           z.begin() + static_cast<std::ptrdiff_t>(z.size() / 2)));
        CHECK_THAT(
            input_error([&] { NrrdVolume v(path); }),
            Contains(path) && Contains("gzip stream is truncated") && Contains("expected 210"));
    }
    SECTION("a gzip stream holding more data than the sizes say") {
        write_bytes(path, text(gz) + gzip(data + Bytes(1, 0)));
        CHECK_THAT(input_error([&] { NrrdVolume v(path); }),
                   Contains(path) && Contains("more than 210 bytes"));
    }
    SECTION("raw data under a gzip encoding") {
        write_bytes(path, text(gz) + data);
        CHECK_THAT(input_error([&] { NrrdVolume v(path); }),
                   Contains(path) && Contains("not a gzip stream"));
    }
}

TEST_CASE(
    "an unsupported NRRD type, encoding or dimension is rejected naming the file and the value",
    "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.nrrd");
    auto reject = [&](const std::string& header, const std::string& value) {
        write_bytes(path, text(header) + Bytes(1000, 0));
        CAPTURE(header);
        CHECK_THAT(input_error([&] { NrrdVolume v(path); }), Contains(path) && Contains(value));
    };
    reject(nrrd_header("int64", kDims, "endian: little\nencoding: raw\n"), "type = \"int64\"");
    reject(nrrd_header("block", kDims, "encoding: raw\n"), "type = \"block\"");
    reject(nrrd_header("uint8", kDims, "encoding: ascii\n"),
           "encoding = \"ascii\"; expected raw or gzip");
    reject(nrrd_header("uint8", kDims, "encoding: bzip2\n"), "encoding = \"bzip2\"");
    reject(nrrd_header("uint8", kDims, "encoding: hex\n"), "encoding = \"hex\"");
    reject("NRRD0004\ntype: uint8\ndimension: 2\nsizes: 9 7\nencoding: raw\n\n",
           "dimension = \"2\"");
    reject("NRRD0004\ntype: uint8\ndimension: 4\nsizes: 3 9 7 5\nencoding: raw\n\n",
           "sizes = \"3 9 7 5\"");
    reject("NRRD0004\ntype: uint8\ndimension: 3\nsizes: 9 7\nencoding: raw\n\n", "sizes = \"9 7\"");
    reject(nrrd_header("uint8", {9, 7, 1}, "encoding: raw\n"), "dims = [9, 7, 1]");
}

TEST_CASE(
    "an NRRD header with a bad magic, an unknown field, no endian or a rotated grid is rejected "
    "naming the file and the value",
    "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.nrrd");
    auto reject = [&](const std::string& header, const std::string& value) {
        write_bytes(path, text(header) + Bytes(315 * 2, 0));
        CAPTURE(header);
        CHECK_THAT(input_error([&] { NrrdVolume v(path); }), Contains(path) && Contains(value));
    };
    reject("NRRD0009\ntype: uint8\n\n", "NRRD0001");
    reject("P5 9 7\n255\n", "not an NRRD file");
    reject(nrrd_header("uint8", kDims, "encoding: raw\ncolour: red\n"),
           "unknown NRRD field \"colour\"");
    reject(nrrd_header("uint8", kDims, "encoding: raw\nthis is not a field\n"),
           "\"this is not a field\"");
    reject(nrrd_header("uint8", kDims, "encoding: raw\nencoding: gzip\n"), "appears again");
    reject(nrrd_header("uint16", kDims, "encoding: raw\n"), "no \"endian\" field");
    reject(nrrd_header("uint8", kDims, "endian: middle\nencoding: raw\n"), "endian = \"middle\"");
    reject("NRRD0004\ntype: uint8\ndimension: 3\nencoding: raw\n\n", "no \"sizes\" field");
    reject(nrrd_header("uint8", kDims,
                       "encoding: raw\nspace directions: (1,0,0) (0,0.7,0.7) (0,-0.7,0.7)\n"),
           "space directions = \"(1,0,0) (0,0.7,0.7) (0,-0.7,0.7)\"; axis 1 is (0, 0.7, 0.7)");
    reject(nrrd_header("uint8", kDims, "encoding: raw\nspacings: 1 0 1\n"), "spacings = \"1 0 1\"");
    reject(
        nrrd_header("uint8", kDims,
                    "encoding: raw\nspacings: 1 1 1\nspace directions: (1,0,0) (0,1,0) (0,0,1)\n"),
        "both \"spacings\" and \"space directions\"");
    reject(nrrd_header("uint8", kDims, "encoding: gzip\nbyte skip: -1\n"), "byte skip = \"-1\"");
    write_bytes(path, text("NRRD0004\ntype: uint8\ndimension: 3\nsizes: 9 7 5\nencoding: raw"));
    CHECK_THAT(input_error([&] { NrrdVolume v(path); }),
               Contains(path) && Contains("no blank line"));
}

TEST_CASE("a LIST or printf-pattern NRRD data file is rejected naming the header and the form",
          "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.nhdr");
    write_bytes(path, text(nrrd_header("uint8", kDims, "encoding: raw\ndata file: LIST\n")) +
                          text("a.raw\nb.raw\n"));
    CHECK_THAT(input_error([&] { NrrdVolume v(path); }),
               Contains(path) && Contains("data file = \"LIST\"") && Contains("single data file"));
    write_bytes(path, text(nrrd_header("uint8", kDims,
                                       "encoding: raw\ndata file: slice%03d.raw 1 5 1 2\n")));
    CHECK_THAT(input_error([&] { NrrdVolume v(path); }),
               Contains(path) && Contains("slice%03d.raw 1 5 1 2"));
}

TEST_CASE("a missing NRRD file, a directory and a missing data file are rejected naming the path",
          "[render][formats]") {
    TempDir dir;
    CHECK_THAT(input_error([&] { NrrdVolume v(dir.file("none.nrrd")); }),
               Contains(dir.file("none.nrrd")) && Contains("cannot open"));
    CHECK_THAT(input_error([&] { NrrdVolume v(dir.path().string()); }),
               Contains(dir.path().string()) && Contains("is a directory"));
    write_bytes(dir.file("v.nhdr"),
                text(nrrd_header("uint8", kDims, "encoding: raw\ndata file: gone.raw\n")));
    CHECK_THAT(
        input_error([&] { NrrdVolume v(dir.file("v.nhdr")); }),
        Contains(dir.file("v.nhdr")) && Contains(dir.file("gone.raw")) && Contains("cannot open"));
}

// =============================================================================================
// NIfTI

TEST_CASE("a NIfTI-1 .nii file is read block by block from vox_offset on", "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.nii");
    auto values = make_values<std::uint16_t>(kDims, [](auto g) { return g * 101 + 7; });
    NiftiSpec spec;
    spec.pixdim = {0.5, -2, 3};
    write_bytes(path, nifti1_header(spec) + encode(values));
    NiftiVolume volume(path);
    CHECK(volume.name() == path);
    CHECK_FALSE(volume.is_scaled());
    CHECK(volume.desc().spacing.x == 0.5);
    CHECK(volume.desc().spacing.y == 2);
    CHECK(volume.desc().spacing.z == 3);
    check_blocks(volume, kDims, values);
}

// A header extension of `esize` bytes (code 6, a comment) after the header's 4 flag bytes, with
// vox_offset moved past it; `claimed` is what its esize field says (a lie when != esize).
Bytes with_extension(Bytes header, std::int32_t esize, std::int32_t claimed) {
    header[348] = 1;  // the extension flag
    Bytes ext(static_cast<std::size_t>(esize), 'x');
    const std::int32_t code = 6;
    std::memcpy(ext.data(), &claimed, 4);
    std::memcpy(ext.data() + 4, &code, 4);
    const float vox_offset = 352.0f + float(esize);
    std::memcpy(header.data() + 108, &vox_offset, 4);
    return header + ext;
}

TEST_CASE("a NIfTI header extension is skipped; one that claims more than the file is refused",
          "[render][formats]") {
    // nifticlib allocates what an extension claims, bounded only by the header's own
    // vox_offset: a 600-byte file made it allocate 541 MB (found by fuzzing,
    // tests/fuzz/regressions/nifti). Tessera checks each extension against the file first.
    TempDir dir;
    auto values = make_values<std::uint16_t>(kDims, [](auto g) { return g * 3 + 1; });
    const std::string good = dir.file("ext.nii");
    write_bytes(good, with_extension(nifti1_header(NiftiSpec{}), 32, 32) + encode(values));
    NiftiVolume volume(good);
    check_blocks(volume, kDims, values);
    const std::string bad = dir.file("lying_ext.nii");
    Bytes lying = with_extension(nifti1_header(NiftiSpec{}), 32, 1 << 29);
    const float huge_offset = 1e12f;  // so that vox_offset does not bound the claim
    std::memcpy(lying.data() + 108, &huge_offset, 4);
    write_bytes(bad, lying + encode(values));
    CHECK_THAT(input_error([&] { NiftiVolume v(bad); }),
               Contains(bad) && Contains("header extension at byte 352 claims 536870912 bytes"));
}

TEST_CASE("a .nii.gz file is inflated once and read block by block", "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.nii.gz");
    auto values = make_values<float>(kDims, [](auto g) { return g * 0.25 - 20; });
    NiftiSpec spec;
    spec.datatype = DT_FLOAT32;
    spec.bitpix = 32;
    spec.slope = 1;  // (1, 0) is no scaling
    write_bytes(path, gzip(nifti1_header(spec) + encode(values)));
    NiftiVolume volume(path);
    CHECK_FALSE(volume.is_scaled());
    check_blocks(volume, kDims, values);
}

TEST_CASE("a scaled NIfTI volume loads as float32 of value * scl_slope + scl_inter",
          "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.nii");
    SECTION("int16") {
        auto values = make_values<std::int16_t>(kDims, [](auto g) { return g * 97 - 15000; });
        NiftiSpec spec;
        spec.datatype = DT_INT16;
        spec.slope = 0.5;
        spec.inter = -10;
        write_bytes(path, nifti1_header(spec) + encode(values));
        std::vector<float> expected;
        for (auto v : values) expected.push_back(static_cast<float>(v * 0.5 - 10));
        NiftiVolume volume(path);
        CHECK(volume.is_scaled());
        check_blocks(volume, kDims, expected);
    }
    SECTION("uint8 with an intercept only") {
        auto values = make_values<std::uint8_t>(kDims8, [](auto g) { return g; });
        NiftiSpec spec;
        spec.dim = {3, kDims8[0], kDims8[1], kDims8[2]};
        spec.datatype = DT_UINT8;
        spec.bitpix = 8;
        spec.slope = 1;
        spec.inter = 100;
        write_bytes(path, nifti1_header(spec) + encode(values));
        std::vector<float> expected;
        for (auto v : values) expected.push_back(static_cast<float>(v + 100));
        check_blocks(NiftiVolume(path), kDims8, expected);
    }
}

TEST_CASE("big-endian NIfTI-1, NIfTI-2, .hdr/.img pairs and 4D images with one time point are read",
          "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.nii");
    auto values = make_values<std::int16_t>(kDims, [](auto g) { return g * 97 - 15000; });
    NiftiSpec spec;
    spec.datatype = DT_INT16;
    SECTION("big-endian NIfTI-1") {
        spec.big_endian = true;
        write_bytes(path, nifti1_header(spec) + encode(values, true));
        check_blocks(NiftiVolume(path), kDims, as_float(values));
    }
    SECTION("NIfTI-2") {
        spec.pixdim = {1.25, 1, 1};
        write_bytes(path, nifti2_header(spec) + encode(values));
        NiftiVolume volume(path);
        CHECK(volume.desc().spacing.x == 1.25);
        check_blocks(volume, kDims, as_float(values));
    }
    SECTION("a .hdr/.img pair") {
        spec.pair = true;
        write_bytes(dir.file("v.hdr"), nifti1_header(spec));
        write_bytes(dir.file("v.img"), encode(values));
        NiftiVolume volume(dir.file("v.hdr"));
        CHECK(volume.name() == dir.file("v.hdr"));
        check_blocks(volume, kDims, as_float(values));
        write_bytes(dir.file("v.img"), encode(values) + Bytes(2, 0));
        CHECK_THAT(
            input_error([&] { NiftiVolume v(dir.file("v.hdr")); }),
            Contains(dir.file("v.img")) && Contains(dir.file("v.hdr")) && Contains("632 bytes"));
    }
    SECTION("dim[0] = 4, dim[4] = 1") {
        spec.dim = {4, 9, 7, 5, 1};
        write_bytes(path, nifti1_header(spec) + encode(values));
        check_blocks(NiftiVolume(path), kDims, as_float(values));
    }
}

TEST_CASE(
    "NIfTI data shorter or longer than the header's dims is rejected naming the file and sizes",
    "[render][formats]") {
    TempDir dir;
    NiftiSpec spec;  // uint16 9x7x5: 630 bytes after 352
    const Bytes data = encode(make_values<std::uint16_t>(kDims, [](auto g) { return g; }));
    SECTION("truncated .nii") {
        const std::string path = dir.file("v.nii");
        write_bytes(path, nifti1_header(spec) + Bytes(data.begin(), data.begin() + 600));
        CHECK_THAT(input_error([&] { NiftiVolume v(path); }),
                   Contains(path) && Contains("952 bytes") && Contains("expected 982") &&
                       Contains("vox_offset"));
    }
    SECTION(".nii dims smaller than the data") {
        const std::string path = dir.file("v.nii");
        spec.dim = {3, 9, 7, 4};
        write_bytes(path, nifti1_header(spec) + data);
        CHECK_THAT(input_error([&] { NiftiVolume v(path); }),
                   Contains(path) && Contains("982 bytes") && Contains("9x7x4 voxels"));
    }
    SECTION("truncated .nii.gz") {
        const std::string path = dir.file("v.nii.gz");
        write_bytes(path, gzip(nifti1_header(spec) + Bytes(data.begin(), data.begin() + 100)));
        CHECK_THAT(input_error([&] { NiftiVolume v(path); }),
                   Contains(path) && Contains("inflates to 452 bytes") && Contains("expected 982"));
    }
}

TEST_CASE(
    "a NIfTI datatype other than 8-, 16-, 32-bit integers and 32-, 64-bit floats is rejected "
    "naming it",
    "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.nii");
    for (auto [datatype, bitpix, name] :
         {std::tuple{DT_RGB24, 24, "RGB24"}, std::tuple{DT_COMPLEX64, 64, "COMPLEX64"},
          std::tuple{DT_INT64, 64, "INT64"}}) {
        NiftiSpec spec;
        spec.datatype = datatype;
        spec.bitpix = bitpix;
        write_bytes(path, nifti1_header(spec) + Bytes(315 * static_cast<size_t>(bitpix) / 8, 0));
        CAPTURE(name);
        CHECK_THAT(
            input_error([&] { NiftiVolume v(path); }),
            Contains(path) && Contains(fmt::format("datatype = {}", datatype)) && Contains(name));
    }
}

TEST_CASE("a NIfTI image that is not 3D is rejected naming the file and its dims",
          "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.nii");
    for (const auto& [dim, shown] :
         {std::pair{std::vector<std::int64_t>{2, 9, 7}, "dim = [2, 9, 7]"},
          std::pair{std::vector<std::int64_t>{4, 9, 7, 5, 3}, "dim = [4, 9, 7, 5, 3]"},
          std::pair{std::vector<std::int64_t>{5, 9, 7, 5, 1, 3}, "dim = [5, 9, 7, 5, 1, 3]"}}) {
        NiftiSpec spec;
        spec.dim = dim;
        write_bytes(path, nifti1_header(spec) + Bytes(315 * 2 * 3, 0));
        CAPTURE(shown);
        CHECK_THAT(input_error([&] { NiftiVolume v(path); }), Contains(path) && Contains(shown));
    }
}

TEST_CASE("a zero or infinite NIfTI pixdim is rejected naming the file and the value",
          "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.nii");
    NiftiSpec spec;
    spec.pixdim = {1, 0, 1};
    write_bytes(path, nifti1_header(spec) + Bytes(630, 0));
    CHECK_THAT(input_error([&] { NiftiVolume v(path); }),
               Contains(path) && Contains("pixdim[2] = 0"));
    spec.pixdim = {1, 1, std::numeric_limits<double>::infinity()};
    spec.big_endian = true;
    write_bytes(path, nifti1_header(spec) + Bytes(630, 0));
    CHECK_THAT(input_error([&] { NiftiVolume v(path); }),
               Contains(path) && Contains("pixdim[3] = inf"));
}

TEST_CASE(
    "a missing NIfTI file, a directory and a file that is not NIfTI are rejected naming the path",
    "[render][formats]") {
    TempDir dir;
    CHECK_THAT(input_error([&] { NiftiVolume v(dir.file("none.nii")); }),
               Contains(dir.file("none.nii")) && Contains("cannot open"));
    CHECK_THAT(input_error([&] { NiftiVolume v(dir.path().string()); }),
               Contains(dir.path().string()) && Contains("is a directory"));
    write_bytes(dir.file("text.nii"), Bytes(1000, 'x'));
    CHECK_THAT(input_error([&] { NiftiVolume v(dir.file("text.nii")); }),
               Contains(dir.file("text.nii")) && Contains("not a readable NIfTI"));
}

// =============================================================================================
// HDF5

TEST_CASE("a uint8 HDF5 dataset is read block by block with the last HDF5 dimension as x",
          "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.h5");
    auto values = make_values<std::uint8_t>(kDims8, [](auto g) { return g; });
    write_h5(path, {{"/volume", H5T_STD_U8LE, H5T_NATIVE_UINT8, c_shape(kDims8), values.data(),
                     std::vector<double>{0.5, 1, 2}}});
    Hdf5Volume volume(path, "/volume");
    CHECK(volume.name() == path);
    CHECK(volume.dataset() == "/volume");
    CHECK(volume.desc().spacing.x == 0.5);
    CHECK(volume.desc().spacing.z == 2);
    check_blocks(volume, kDims8, values);
}

TEST_CASE(
    "chunked, compressed float64 and big-endian int16 HDF5 datasets in a group load as float32",
    "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.h5");
    auto doubles = make_values<double>(kDims, [](auto g) { return g * 0.1 - 7; });
    auto shorts = make_values<std::int16_t>(kDims, [](auto g) { return g * 97 - 15000; });
    auto words = make_values<std::uint16_t>(kDims, [](auto g) { return g * 101 + 7; });
    write_h5(path, {{"/group/density", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, c_shape(kDims),
                     doubles.data(), std::nullopt, true},
                    {"/group/counts", H5T_STD_I16BE, H5T_NATIVE_INT16, c_shape(kDims),
                     shorts.data(), std::nullopt},
                    {"words", H5T_STD_U16BE, H5T_NATIVE_UINT16, c_shape(kDims), words.data(),
                     std::nullopt}});
    Hdf5Volume density(path, "/group/density");
    CHECK(density.desc().spacing.x == 1);
    CHECK(density.desc().spacing.y == 1);
    CHECK(density.desc().spacing.z == 1);
    check_blocks(density, kDims, as_float(doubles));
    check_blocks(Hdf5Volume(path, "group/counts"), kDims, as_float(shorts));
    check_blocks(Hdf5Volume(path, "/words"), kDims, words);
}

TEST_CASE(
    "a missing HDF5 dataset, group or a group in place of a dataset is rejected naming the file "
    "and the dataset",
    "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.h5");
    auto values = make_values<std::uint8_t>(kDims8, [](auto g) { return g; });
    write_h5(path, {{"/group/volume", H5T_STD_U8LE, H5T_NATIVE_UINT8, c_shape(kDims8),
                     values.data(), std::nullopt}});
    CHECK_THAT(input_error([&] { Hdf5Volume v(path, "/volume"); }),
               Contains(path) && Contains("no object \"/volume\""));
    CHECK_THAT(input_error([&] { Hdf5Volume v(path, "/other/volume"); }),
               Contains(path) && Contains("no object \"/other\"") && Contains("/other/volume"));
    CHECK_THAT(input_error([&] { Hdf5Volume v(path, "/group"); }),
               Contains(path) && Contains("dataset \"/group\": is a group"));
}

TEST_CASE(
    "an HDF5 dataset that is not 3D or has an unsupported type is rejected naming the file, "
    "dataset and value",
    "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.h5");
    std::vector<std::int64_t> longs(315);
    std::vector<std::uint8_t> bytes(315 * 2);
    write_h5(
        path,
        {{"/flat", H5T_STD_U8LE, H5T_NATIVE_UINT8, {63, 5}, bytes.data(), std::nullopt},
         {"/four", H5T_STD_U8LE, H5T_NATIVE_UINT8, {2, 5, 7, 9}, bytes.data(), std::nullopt},
         {"/longs", H5T_STD_I64LE, H5T_NATIVE_INT64, c_shape(kDims), longs.data(), std::nullopt},
         {"/thin", H5T_STD_U8LE, H5T_NATIVE_UINT8, {1, 7, 9}, bytes.data(), std::nullopt}});
    CHECK_THAT(
        input_error([&] { Hdf5Volume v(path, "/flat"); }),
        Contains(path) && Contains("\"/flat\"") && Contains("shape is [63, 5] (2 dimensions)"));
    CHECK_THAT(input_error([&] { Hdf5Volume v(path, "/four"); }),
               Contains(path) && Contains("shape is [2, 5, 7, 9]"));
    CHECK_THAT(input_error([&] { Hdf5Volume v(path, "/longs"); }),
               Contains(path) && Contains("\"/longs\"") && Contains("8-byte integer"));
    CHECK_THAT(input_error([&] { Hdf5Volume v(path, "/thin"); }),
               Contains(path) && Contains("dims = [9, 7, 1]"));
}

TEST_CASE("a bad HDF5 spacing attribute is rejected naming the file and the values",
          "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.h5");
    std::vector<std::uint8_t> bytes(315);
    write_h5(path, {{"/two", H5T_STD_U8LE, H5T_NATIVE_UINT8, c_shape(kDims), bytes.data(),
                     std::vector<double>{1, 2}},
                    {"/zero", H5T_STD_U8LE, H5T_NATIVE_UINT8, c_shape(kDims), bytes.data(),
                     std::vector<double>{1, 0, 1}}});
    CHECK_THAT(input_error([&] { Hdf5Volume v(path, "/two"); }),
               Contains(path) && Contains("\"spacing\" holds 2"));
    CHECK_THAT(input_error([&] { Hdf5Volume v(path, "/zero"); }),
               Contains(path) && Contains("\"/zero\"") && Contains("spacing = (1, 0, 1)"));
}

TEST_CASE(
    "a truncated HDF5 file, a file that is not HDF5, a missing file and a directory are rejected "
    "naming the path",
    "[render][formats]") {
    TempDir dir;
    const std::string path = dir.file("v.h5");
    std::vector<std::uint8_t> bytes(315);
    write_h5(path, {{"/volume", H5T_STD_U8LE, H5T_NATIVE_UINT8, c_shape(kDims), bytes.data(),
                     std::nullopt}});
    fs::resize_file(path, fs::file_size(path) - 200);
    CHECK_THAT(input_error([&] { Hdf5Volume v(path, "/volume"); }),
               Contains(path) && Contains("HDF5 cannot open") && Contains("truncated"));
    write_bytes(dir.file("text.h5"), text("not an HDF5 file"));
    CHECK_THAT(input_error([&] { Hdf5Volume v(dir.file("text.h5"), "/volume"); }),
               Contains(dir.file("text.h5")) && Contains("HDF5 cannot open"));
    CHECK_THAT(input_error([&] { Hdf5Volume v(dir.file("none.h5"), "/volume"); }),
               Contains(dir.file("none.h5")) && Contains("cannot open"));
    CHECK_THAT(input_error([&] { Hdf5Volume v(dir.path().string(), "/volume"); }),
               Contains(dir.path().string()) && Contains("is a directory"));
}

// =============================================================================================

TEST_CASE("blocks of NRRD, NIfTI and HDF5 volumes load correctly from several threads at once",
          "[render][formats]") {
    TempDir dir;
    auto values = make_values<std::uint16_t>(kDims, [](auto g) { return g * 101 + 7; });
    write_bytes(dir.file("v.nrrd"),
                text(nrrd_header("uint16", kDims, "endian: little\nencoding: gzip\n")) +
                    gzip(encode(values)));
    write_bytes(dir.file("v.nii"), nifti1_header(NiftiSpec{}) + encode(values));
    write_h5(dir.file("v.h5"), {{"/volume", H5T_STD_U16LE, H5T_NATIVE_UINT16, c_shape(kDims),
                                 values.data(), std::nullopt}});
    NrrdVolume nrrd(dir.file("v.nrrd"));
    NiftiVolume nifti(dir.file("v.nii"));
    Hdf5Volume hdf5(dir.file("v.h5"), "/volume");
    const int num_threads = GENERATE(2, 4, 8);
    for (const VolumeSource* volume :
         {static_cast<const VolumeSource*>(&nrrd), static_cast<const VolumeSource*>(&nifti),
          static_cast<const VolumeSource*>(&hdf5)}) {
        BlockLayout layout(volume->desc(), {2, 2, 2});
        std::atomic<int> mismatches{0};
        std::vector<std::thread> threads;
        for (int t = 0; t < num_threads; ++t) {
            threads.emplace_back([&, t] {
                for (int round = 0; round < 4; ++round) {
                    for (std::int32_t id = t % layout.num_blocks(); id < layout.num_blocks();
                         ++id) {
                        const BlockExtent& e = layout.extent(id);
                        BlockData b = volume->load_block(e);
                        const auto* v = reinterpret_cast<const std::uint16_t*>(b.data);
                        Index3 d = e.voxel_dims();
                        for (std::int64_t k = 0; k < d[2]; ++k)
                            for (std::int64_t j = 0; j < d[1]; ++j)
                                for (std::int64_t i = 0; i < d[0]; ++i) {
                                    auto g = (e.voxel_lo[0] + i) +
                                             9 * ((e.voxel_lo[1] + j) + 7 * (e.voxel_lo[2] + k));
                                    if (v[i + d[0] * (j + d[1] * k)] !=
                                        values[static_cast<size_t>(g)])
                                        ++mismatches;
                                }
                    }
                }
            });
        }
        for (auto& t : threads) t.join();
        CAPTURE(volume->name(), num_threads);
        CHECK(mismatches == 0);
    }
}
