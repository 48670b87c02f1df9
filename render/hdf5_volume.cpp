#include "render/hdf5_volume.h"

#include "render/detail/voxel_file.h"
#include "runtime/input_error.h"

#include <hdf5.h>

#include <mutex>
#include <type_traits>
#include <vector>

#include <fmt/format.h>

namespace tessera::render {
namespace {

static_assert(std::is_same_v<hid_t, std::int64_t>, "Hdf5Volume keeps hid_t as std::int64_t");

// Debian's libhdf5 is the serial build without --enable-threadsafe: every HDF5 call of every
// Hdf5Volume takes this lock.
std::mutex& hdf5_mutex() {
    static std::mutex mutex;
    return mutex;
}

// Takes the HDF5 lock and turns off HDF5's printing of errors to stderr (library code never
// prints; failures become InputErrors with hdf5_error()'s text).
class Hdf5Lock {
  public:
    Hdf5Lock() : lock_(hdf5_mutex()) { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); }

  private:
    std::lock_guard<std::mutex> lock_;
};

// An owned HDF5 identifier, closed with `close` (under the HDF5 lock, which its owner holds).
class Hid {
  public:
    Hid(hid_t id, herr_t (*close)(hid_t)) : id_(id), close_(close) {}
    ~Hid() {
        if (id_ >= 0) close_(id_);
    }
    Hid(const Hid&) = delete;
    Hid& operator=(const Hid&) = delete;
    hid_t get() const { return id_; }
    bool ok() const { return id_ >= 0; }
    hid_t release() {
        hid_t id = id_;
        id_ = -1;
        return id;
    }

  private:
    hid_t id_;
    herr_t (*close_)(hid_t);
};

// The most specific message on HDF5's error stack; clears the stack.
std::string hdf5_error() {
    std::string message;
    auto innermost = [](unsigned n, const H5E_error2_t* error, void* data) -> herr_t {
        if (n == 0 && error->desc) *static_cast<std::string*>(data) = error->desc;
        return 0;
    };
    H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, innermost, &message);
    H5Eclear2(H5E_DEFAULT);
    return message.empty() ? std::string("no detail from HDF5") : message;
}

// Throws unless every component of `dataset` ("/a/b/c") exists, naming the first missing one.
void check_path_exists(hid_t file, const std::string& path, const std::string& dataset) {
    std::size_t pos = 0;
    while (pos < dataset.size()) {
        std::size_t slash = dataset.find('/', pos + 1);
        std::string prefix = dataset.substr(0, slash);
        pos = slash == std::string::npos ? dataset.size() : slash;
        if (prefix.empty() || prefix == "/") continue;
        if (H5Lexists(file, prefix.c_str(), H5P_DEFAULT) <= 0) {
            hdf5_error();
            throw InputError(
                fmt::format("{}: has no object \"{}\"; expected dataset \"{}\" to exist", path,
                            prefix, dataset));
        }
    }
}

// The ScalarType a dataset of `type` loads as; throws naming the type otherwise.
ScalarType load_type(hid_t type, const std::string& where) {
    const H5T_class_t type_class = H5Tget_class(type);
    const std::size_t size = H5Tget_size(type);
    const bool is_signed = type_class == H5T_INTEGER && H5Tget_sign(type) == H5T_SGN_2;
    if (type_class == H5T_INTEGER && size == 1)
        return is_signed ? ScalarType::Float32 : ScalarType::UInt8;
    if (type_class == H5T_INTEGER && size == 2)
        return is_signed ? ScalarType::Float32 : ScalarType::UInt16;
    if (type_class == H5T_INTEGER && size == 4) return ScalarType::Float32;
    if (type_class == H5T_FLOAT && (size == 4 || size == 8)) return ScalarType::Float32;
    const char* name = type_class == H5T_INTEGER    ? "integer"
                       : type_class == H5T_FLOAT    ? "float"
                       : type_class == H5T_STRING   ? "string"
                       : type_class == H5T_COMPOUND ? "compound"
                       : type_class == H5T_ENUM     ? "enum"
                       : type_class == H5T_ARRAY    ? "array"
                                                    : "non-numeric";
    throw InputError(fmt::format(
        "{}: type is {}-byte {}; expected an 8-, 16- or 32-bit integer or a 32- or 64-bit float",
        where, size, name));
}

hid_t memory_type(ScalarType type) {
    switch (type) {
        case ScalarType::UInt8:
            return H5T_NATIVE_UINT8;
        case ScalarType::UInt16:
            return H5T_NATIVE_UINT16;
        case ScalarType::Float32:
            return H5T_NATIVE_FLOAT;
    }
    return H5T_NATIVE_FLOAT;
}

// The dataset's "spacing" attribute (x y z), or (1, 1, 1) without one.
Vec3 read_spacing(hid_t dataset, const std::string& where) {
    htri_t has = H5Aexists(dataset, "spacing");
    if (has < 0)
        throw InputError(
            fmt::format("{}: cannot look up attribute \"spacing\": {}", where, hdf5_error()));
    if (has == 0) return {1, 1, 1};
    Hid attr(H5Aopen(dataset, "spacing", H5P_DEFAULT), H5Aclose);
    Hid space(attr.ok() ? H5Aget_space(attr.get()) : -1, H5Sclose);
    Hid type(attr.ok() ? H5Aget_type(attr.get()) : -1, H5Tclose);
    if (!space.ok() || !type.ok()) {
        throw InputError(
            fmt::format("{}: cannot open attribute \"spacing\": {}", where, hdf5_error()));
    }
    const hssize_t count = H5Sget_simple_extent_npoints(space.get());
    const H5T_class_t type_class = H5Tget_class(type.get());
    if (count != 3 || (type_class != H5T_INTEGER && type_class != H5T_FLOAT)) {
        throw InputError(fmt::format(
            "{}: attribute \"spacing\" holds {} {} values; expected 3 numbers (x, y, z)", where,
            count,
            type_class == H5T_INTEGER || type_class == H5T_FLOAT ? "numeric" : "non-numeric"));
    }
    double v[3] = {0, 0, 0};
    if (H5Aread(attr.get(), H5T_NATIVE_DOUBLE, v) < 0) {
        throw InputError(
            fmt::format("{}: cannot read attribute \"spacing\": {}", where, hdf5_error()));
    }
    return {v[0], v[1], v[2]};
}

}  // namespace

Hdf5Volume::Hdf5Volume(std::string path, std::string dataset)
    : path_(std::move(path)), dataset_(std::move(dataset)) {
    // Our own open first, for the same missing-file and directory messages as every reader.
    detail::open_for_reading(path_);
    const std::string where = fmt::format("{}: dataset \"{}\"", path_, dataset_);
    Hdf5Lock lock;
    Hid file(H5Fopen(path_.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
    if (!file.ok()) {
        throw InputError(fmt::format("{}: HDF5 cannot open the file ({}); expected an HDF5 file",
                                     path_, hdf5_error()));
    }
    check_path_exists(file.get(), path_, dataset_);
    Hid dset(H5Dopen2(file.get(), dataset_.c_str(), H5P_DEFAULT), H5Dclose);
    if (!dset.ok()) {
        std::string detail = hdf5_error();
        H5O_type_t object_type = H5O_TYPE_UNKNOWN;
        Hid object(H5Oopen(file.get(), dataset_.c_str(), H5P_DEFAULT), H5Oclose);
        if (object.ok() && H5Iget_type(object.get()) == H5I_GROUP) object_type = H5O_TYPE_GROUP;
        hdf5_error();
        throw InputError(object_type == H5O_TYPE_GROUP
                             ? fmt::format("{}: is a group; expected a dataset", where)
                             : fmt::format("{}: cannot open the dataset ({})", where, detail));
    }
    Hid space(H5Dget_space(dset.get()), H5Sclose);
    Hid type(H5Dget_type(dset.get()), H5Tclose);
    if (!space.ok() || !type.ok()) {
        throw InputError(
            fmt::format("{}: cannot read the dataset's shape or type ({})", where, hdf5_error()));
    }
    const int rank = H5Sget_simple_extent_ndims(space.get());
    std::vector<hsize_t> shape(static_cast<size_t>(std::max(rank, 0)));
    if (rank > 0) H5Sget_simple_extent_dims(space.get(), shape.data(), nullptr);
    if (rank != 3) {
        throw InputError(
            fmt::format("{}: shape is [{}] ({} dimensions); expected 3 dimensions [nz, ny, nx] (C "
                        "order, x last)",
                        where, fmt::join(shape, ", "), rank));
    }
    // C order: the last HDF5 dimension varies fastest, so it is x.
    desc_.dims = {static_cast<std::int64_t>(shape[2]), static_cast<std::int64_t>(shape[1]),
                  static_cast<std::int64_t>(shape[0])};
    desc_.type = load_type(type.get(), where);
    desc_.spacing = read_spacing(dset.get(), where);
    has_spacing_ = H5Aexists(dset.get(), "spacing") > 0;
    validate(desc_, where);
    file_ = file.release();
    dataset_id_ = dset.release();
}

Hdf5Volume::~Hdf5Volume() {
    Hdf5Lock lock;
    if (dataset_id_ >= 0) H5Dclose(dataset_id_);
    if (file_ >= 0) H5Fclose(file_);
}

BlockData Hdf5Volume::load_block(const BlockExtent& extent) const {
    BlockData block = allocate_block(extent, desc_.type);
    const Index3 d = extent.voxel_dims();
    const hsize_t start[3] = {static_cast<hsize_t>(extent.voxel_lo[2]),
                              static_cast<hsize_t>(extent.voxel_lo[1]),
                              static_cast<hsize_t>(extent.voxel_lo[0])};
    const hsize_t count[3] = {static_cast<hsize_t>(d[2]), static_cast<hsize_t>(d[1]),
                              static_cast<hsize_t>(d[0])};
    {
        Hdf5Lock lock;
        Hid file_space(H5Dget_space(dataset_id_), H5Sclose);
        Hid memory_space(H5Screate_simple(3, count, nullptr), H5Sclose);
        const bool ok = file_space.ok() && memory_space.ok() &&
                        H5Sselect_hyperslab(file_space.get(), H5S_SELECT_SET, start, nullptr, count,
                                            nullptr) >= 0 &&
                        H5Dread(dataset_id_, memory_type(desc_.type), memory_space.get(),
                                file_space.get(), H5P_DEFAULT, block.storage->data()) >= 0;
        if (!ok) {
            throw InputError(
                fmt::format("{}: dataset \"{}\": cannot read block {} (voxels [{}, {}, {}] to [{}, "
                            "{}, {}]): {}",
                            path_, dataset_, extent.id, extent.voxel_lo[0], extent.voxel_lo[1],
                            extent.voxel_lo[2], extent.voxel_hi[0] - 1, extent.voxel_hi[1] - 1,
                            extent.voxel_hi[2] - 1, hdf5_error()));
        }
    }
    compute_value_ranges(block);
    return block;
}

}  // namespace tessera::render
