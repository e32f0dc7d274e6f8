// latticedb C++ client: a thin RAII layer over the C ABI (latticedb.h). C++17; with C++20,
// std::span in and out.
//
// Thread safety: a latticedb::Client is used by one thread at a time, the one that created it
// (move it, do not share it); create one per thread. Errors are thrown as latticedb::Error,
// which carries the ldb_status code and the library's message.
#ifndef LATTICEDB_HPP
#define LATTICEDB_HPP

#include <array>
#include <chrono>
#include <cstddef>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>
#if __cplusplus >= 202002L
#include <span>
#endif

#include "latticedb.h"

namespace latticedb {

/// A failed call: `code()` is the ldb_status (LDB_NOT_SERVED, LDB_FULL, ...).
class Error : public std::runtime_error {
public:
    Error(int code, const std::string& message) : std::runtime_error(message), code_(code) {}
    int code() const noexcept { return code_; }

private:
    int code_;
};

namespace detail {
inline void check(int32_t status) {
    if (status == LDB_OK) return;
    std::string message(ldb_last_error(nullptr, 0) + 1, '\0');
    message.resize(ldb_last_error(message.data(), message.size()));
    throw Error(status, message.empty() ? ldb_status_text(status) : message);
}
}  // namespace detail

using Info = ldb_info;
using Prediction = ldb_prediction;
using Probability = ldb_probability;

/// The first `output_dims` entries of a prediction's output error.
inline std::vector<double> output_error(const Prediction& p) {
    return std::vector<double>(p.e_y, p.e_y + p.output_dims);
}

/// A connection to the daemon serving one database.
class Client {
public:
    /// Connects to the daemon serving `name` (the file stem), waiting up to `timeout`.
    explicit Client(const std::string& name,
                    std::chrono::milliseconds timeout = std::chrono::seconds(15)) {
        detail::check(ldb_connect(name.c_str(), static_cast<uint32_t>(timeout.count()), &handle_));
    }
    ~Client() { ldb_close(handle_); }
    Client(const Client&) = delete;
    Client& operator=(const Client&) = delete;
    Client(Client&& other) noexcept : handle_(std::exchange(other.handle_, nullptr)) {}
    Client& operator=(Client&& other) noexcept {
        if (this != &other) {
            ldb_close(handle_);
            handle_ = std::exchange(other.handle_, nullptr);
        }
        return *this;
    }

    /// The database's description (current generation and simulation count).
    Info info() const {
        Info out{};
        detail::check(ldb_describe(handle_, &out));
        return out;
    }

    /// Predicts for one error of `dims` coordinates (physical units), `success` by `verdict`
    /// (an `LDB_VERDICT_` code; the cautious verdict by default). Does not allocate.
    Prediction predict(const double* error, std::size_t dims,
                       uint32_t verdict = LDB_VERDICT_CAUTIOUS) const {
        Prediction out{};
        detail::check(ldb_predict_verdict(handle_, error, dims, verdict, &out));
        return out;
    }

    /// Predicts for a fixed-size error.
    template <std::size_t K>
    Prediction predict(const std::array<double, K>& error,
                       uint32_t verdict = LDB_VERDICT_CAUTIOUS) const {
        return predict(error.data(), K, verdict);
    }

    /// Predicts for `count` errors of `dims` coordinates each (row-major).
    std::vector<Prediction> predict_batch(const double* errors, std::size_t count,
                                          std::size_t dims,
                                          uint32_t verdict = LDB_VERDICT_CAUTIOUS) const {
        std::vector<Prediction> out(count);
        detail::check(
            ldb_predict_batch_verdict(handle_, errors, count, dims, verdict, out.data()));
        return out;
    }

    /// The success probability for a Gaussian error density (mean: dims values, covariance:
    /// dims x dims row-major, physical units), by quasi-Monte Carlo with `samples` points.
    Probability success_probability(const double* mean, const double* covariance,
                                    std::size_t dims, uint64_t samples = 65536) const {
        Probability out{};
        detail::check(ldb_success_probability(handle_, mean, covariance, dims, samples, &out));
        return out;
    }

    /// The success probability for a Gaussian error density to a standard error of at most
    /// `standard_error`: the daemon adds directions until the estimate is that precise, in one
    /// round trip (`samples` of the answer says how many it used).
    Probability success_probability_to(const double* mean, const double* covariance,
                                       std::size_t dims, double standard_error) const {
        Probability out{};
        detail::check(
            ldb_success_probability_to(handle_, mean, covariance, dims, standard_error, &out));
        return out;
    }

    /// The success probability of `count` measured errors of `dims` coordinates (row-major).
    Probability success_probability_empirical(const double* samples, std::size_t count,
                                              std::size_t dims,
                                              uint32_t verdict = LDB_VERDICT_SMOOTH) const {
        Probability out{};
        detail::check(
            ldb_success_probability_empirical(handle_, samples, count, dims, verdict, &out));
        return out;
    }

    /// The success probability for a Gaussian mixture of `components` (at most 8): weights,
    /// means (components x dims) and covariances (components matrices dims x dims).
    Probability success_probability_mixture(const double* weights, const double* means,
                                            const double* covariances, std::size_t components,
                                            std::size_t dims, uint64_t samples = 65536) const {
        Probability out{};
        detail::check(ldb_success_probability_mixture(handle_, weights, means, covariances,
                                                      components, dims, samples, &out));
        return out;
    }

    /// The success probability of `count` weighted particles of `dims` coordinates (row-major)
    /// with their `count` weights.
    Probability success_probability_particles(const double* samples, const double* weights,
                                              std::size_t count, std::size_t dims,
                                              uint32_t verdict = LDB_VERDICT_SMOOTH) const {
        Probability out{};
        detail::check(ldb_success_probability_particles(handle_, samples, weights, count, dims,
                                                        verdict, &out));
        return out;
    }

#if __cplusplus >= 202002L
    /// Predicts for one error.
    Prediction predict(std::span<const double> error) const {
        return predict(error.data(), error.size());
    }
    /// Predicts for `errors.size() / dims` errors into `out` (as many predictions).
    void predict_batch(std::span<const double> errors, std::size_t dims,
                       std::span<Prediction> out) const {
        if (dims == 0 || errors.size() != out.size() * dims)
            throw Error(LDB_BAD_INPUT, "predict_batch: errors.size() must be out.size() * dims");
        detail::check(ldb_predict_batch(handle_, errors.data(), out.size(), dims, out.data()));
    }
#endif

private:
    ldb_client* handle_ = nullptr;
};

/// A local client: predictions computed in this process on the snapshot the daemon publishes
/// of each generation, bit for bit the daemon's answers at in-process speed (through the
/// daemon until a first snapshot is installed).
class LocalClient {
public:
    /// Starts a local client of `name`, at once (a daemon started later is found);
    /// `timeout` bounds each round trip made before the first snapshot.
    explicit LocalClient(const std::string& name,
                         std::chrono::milliseconds timeout = std::chrono::seconds(15)) {
        detail::check(
            ldb_local_connect(name.c_str(), static_cast<uint32_t>(timeout.count()), &handle_));
    }
    ~LocalClient() { ldb_local_close(handle_); }
    LocalClient(const LocalClient&) = delete;
    LocalClient& operator=(const LocalClient&) = delete;
    LocalClient(LocalClient&& other) noexcept : handle_(std::exchange(other.handle_, nullptr)) {}
    LocalClient& operator=(LocalClient&& other) noexcept {
        if (this != &other) {
            ldb_local_close(handle_);
            handle_ = std::exchange(other.handle_, nullptr);
        }
        return *this;
    }

    /// Waits up to `limit` for a first snapshot; throws (LDB_TIMEOUT) if none is installed.
    void wait(std::chrono::milliseconds limit) const {
        detail::check(ldb_local_wait(handle_, static_cast<uint32_t>(limit.count())));
    }

    /// The generation answers are computed on here, or 0 while they go through the daemon.
    uint64_t local_generation() const {
        uint32_t local = 0;
        uint64_t generation = 0;
        detail::check(ldb_local_status(handle_, &local, &generation));
        return local ? generation : 0;
    }

    /// Predicts for one error of `dims` coordinates (physical units), `success` by `verdict`.
    Prediction predict(const double* error, std::size_t dims,
                       uint32_t verdict = LDB_VERDICT_CAUTIOUS) const {
        Prediction out{};
        detail::check(ldb_local_predict(handle_, error, dims, verdict, &out));
        return out;
    }

    /// Predicts for `count` errors of `dims` coordinates each (row-major), on this thread.
    std::vector<Prediction> predict_batch(const double* errors, std::size_t count,
                                          std::size_t dims,
                                          uint32_t verdict = LDB_VERDICT_CAUTIOUS) const {
        std::vector<Prediction> out(count);
        detail::check(ldb_local_predict_batch(handle_, errors, count, dims, verdict, out.data()));
        return out;
    }

private:
    ldb_local* handle_ = nullptr;
};

}  // namespace latticedb

#endif  // LATTICEDB_HPP
