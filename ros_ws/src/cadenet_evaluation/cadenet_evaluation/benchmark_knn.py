"""
benchmark_knn: time of one SED query (rec* + weather vote) against the number of entries, one core.

    benchmark_knn [--entries 1000,10000,100000] [--queries 200] [--dimension 1280] [--synthetic]
                  [--output DIR]

Entries are DAWN-like descriptors (the default descriptor's, 661-d; ``--descriptor embedding``
for the 1280-d penultimate embedding): interpolations of two real DAWN descriptors of the same
condition (weight U(0.6, 1)) plus a little noise, renormalised (from the evaluate_weather cache;
``--synthetic`` or no DAWN: clustered random unit vectors). Each size is loaded into an in-memory
SED, then for held-out queries it times (medians, one BLAS/torch thread):
- ``exact``: brute force, full-dimension float32 matrix-vector product + argpartition;
- ``index``: EmbeddingIndex.search as the node uses it (exact up to 10,000 entries, PCA-128
  candidates re-ranked exactly above);
- ``query``: knn_query end to end (search, trusted-label vote, recommendation);
and the recall of ``index`` against ``exact`` (share of the exact 5 nearest it returns). Goal:
a query <= 5 ms with 100,000 entries. Writes benchmark_knn.json and benchmark_knn.png to
``--output`` (results/benchmark_knn). Other processes make times noisy: compare medians.
"""
from __future__ import annotations

import os

for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")  # one core, before numpy loads

import argparse  # noqa: E402, I100 (os first: the environment above must precede numpy)
import pathlib  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from cadenet_common.conditions import SOURCE_CLIP, SOURCE_GROUND_TRUTH, SOURCE_KNN  # noqa: E402
from cadenet_experience.knn import DEFAULT_K, DEFAULT_WEATHER_K, knn_query, top_k  # noqa: E402

GOAL_MS = 5.0
GOAL_ENTRIES = 100_000


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--entries", default="1000,10000,30000,100000", help="comma-separated SED sizes")
    parser.add_argument("--queries", type=int, default=200)
    parser.add_argument("--dimension", type=int, default=1280, help="for --synthetic")
    parser.add_argument("--synthetic", action="store_true", help="clustered random vectors instead of DAWN-like")
    parser.add_argument("--dawn", type=pathlib.Path, default=None)
    parser.add_argument("--descriptor", default=None, help="scene descriptor of the DAWN-like entries "
                        "(default: cadenet_experience.descriptor.DEFAULT_DESCRIPTOR)")
    parser.add_argument("--reduced-dimension", type=int, default=128, help="PCA dimensions above 10,000 entries")
    parser.add_argument("--candidates", type=int, default=256, help="projected candidates re-ranked exactly")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", type=pathlib.Path, default=pathlib.Path("results/benchmark_knn"))
    return parser.parse_args(argv)


def dawn_base(args):
    """(embeddings, conditions) of DAWN, or None with a reason."""
    from cadenet_training.dawn_embeddings import dawn_root, embed_dawn
    from cadenet_experience.embedding import SceneEmbedder

    root = dawn_root(args.dawn, "benchmark_knn")
    if root is None:
        return None, "DAWN not found"
    from cadenet_experience.descriptor import DEFAULT_DESCRIPTOR

    data = embed_dawn(root, SceneEmbedder(descriptor=args.descriptor or DEFAULT_DESCRIPTOR))
    how = f"DAWN-like, from {len(data)} real {data.embeddings.shape[1]}-d descriptors"
    return (data.embeddings, np.asarray(data.conditions)), how


def normalised(vectors: np.ndarray) -> np.ndarray:
    return (vectors / np.linalg.norm(vectors, axis=1, keepdims=True)).astype(np.float32)


def dawn_like(rng, base, count: int):
    embeddings, conditions = base
    first = rng.integers(0, len(embeddings), count)
    by_condition = {c: np.flatnonzero(conditions == c) for c in np.unique(conditions)}
    second = np.array([rng.choice(by_condition[conditions[i]]) for i in first])
    weight = rng.uniform(0.6, 1.0, (count, 1)).astype(np.float32)
    vectors = weight * embeddings[first] + (1 - weight) * embeddings[second]
    vectors += 0.01 * rng.standard_normal(vectors.shape).astype(np.float32)
    return normalised(vectors), conditions[first]


def synthetic(rng, count: int, dimension: int, clusters: int = 200):
    state = np.random.default_rng(12345)  # the same cluster centres for the database and the queries
    centres = state.standard_normal((clusters, dimension)).astype(np.float32)
    labels = rng.integers(0, clusters, count)
    vectors = centres[labels] + 0.5 * rng.standard_normal((count, dimension)).astype(np.float32)
    names = np.array(["fog", "rain", "sand", "snow"])
    return normalised(vectors), names[labels % 4]


def median_ms(function, queries) -> float:
    times = []
    for query in queries:
        start = time.perf_counter()
        function(query)
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def measure(size: int, vectors, conditions, queries, reduced_dimension: int, candidates: int) -> dict:
    from cadenet_experience.sed import SceneEmbeddingDatabase, SceneEntry

    start = time.perf_counter()
    database = SceneEmbeddingDatabase(":memory:", "benchmark", vectors.shape[1], max_entries=size,
                                      reduced_dimension=reduced_dimension, candidates=candidates)
    rng = np.random.default_rng(size)
    sources = rng.choice([SOURCE_GROUND_TRUTH, SOURCE_KNN, SOURCE_CLIP], size)  # mixed trust, as in use
    for begin in range(0, size, 10_000):
        database.append_many([
            SceneEntry(vectors[i], str(conditions[i]), int(sources[i]), "clahe_lab", {"clip_limit": 2.0},
                       delta_f1=float(rng.normal(0.0, 0.05))) for i in range(begin, min(size, begin + 10_000))])
    load_s = time.perf_counter() - start
    index = database.index
    exact_matrix = index.vectors[: index.used]

    def exact(query):
        return top_k(exact_matrix @ query, DEFAULT_K)

    recall_hits = 0
    for query in queries:
        truth = set(exact(query).tolist())
        recall_hits += len(truth & set(index.search(query, DEFAULT_K)[0].tolist()))
    result = {
        "entries": size, "dimension": int(vectors.shape[1]), "load_s": load_s,
        "mode": "pca-%d + exact re-rank of %d" % (index.reduced_dimension, index.candidates)
        if index.approximate else "exact",
        "exact_ms": median_ms(exact, queries),
        "index_ms": median_ms(lambda q: index.search(q, DEFAULT_K), queries),
        "query_ms": median_ms(lambda q: knn_query(database, q, DEFAULT_K, DEFAULT_WEATHER_K,
                                                  weather_sources=(SOURCE_CLIP, SOURCE_GROUND_TRUTH)), queries),
        "recall_at_5": recall_hits / (DEFAULT_K * len(queries)),
        "memory_mb": (index.vectors.nbytes + (index.reduced.nbytes if index.reduced is not None else 0)) / 2**20,
    }
    database.close()
    return result


def figure_of(rows: list[dict], title: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6.4, 4.2))
    sizes = [r["entries"] for r in rows]
    dimension = rows[0]["dimension"] if rows else 0
    for key, label in (("exact_ms", f"brute force (full {dimension}-d)"), ("index_ms", "EmbeddingIndex.search"),
                       ("query_ms", "knn_query (search + vote + rec*)")):
        axis.plot(sizes, [r[key] for r in rows], marker="o", label=label)
    axis.axhline(GOAL_MS, color="red", linestyle="--", label=f"goal {GOAL_MS:.0f} ms")
    axis.set_xscale("log")
    axis.set_xlabel("SED entries")
    axis.set_ylabel("median ms per query (one core)")
    axis.set_title(title, fontsize=10)
    axis.legend(fontsize=8)
    figure.tight_layout()
    return figure


def main(argv=None) -> int:
    args = parse_args(argv)
    sizes = sorted(int(s) for s in args.entries.split(",") if s.strip())
    rng = np.random.default_rng(args.seed)
    base, how = (None, "synthetic (--synthetic)") if args.synthetic else dawn_base(args)
    if base is None:
        how = f"synthetic clustered vectors ({how})"
        make = lambda count: synthetic(rng, count, args.dimension)  # noqa: E731
    else:
        make = lambda count: dawn_like(rng, base, count)  # noqa: E731
    vectors, conditions = make(max(sizes))
    queries, _ = make(args.queries)
    print(f"benchmark_knn: {how}; {args.queries} held-out queries; one thread "
          f"(OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')})")
    from tqdm import tqdm

    rows = [measure(size, vectors[:size], conditions[:size], queries, args.reduced_dimension, args.candidates)
            for size in tqdm(sizes, desc="SED sizes")]
    print(f"\n{'entries':>9} {'mode':<34}{'exact ms':>9}{'index ms':>9}{'query ms':>9}{'recall@5':>9}"
          f"{'MB':>7}{'load s':>8}")
    for r in rows:
        print(f"{r['entries']:>9} {r['mode']:<34}{r['exact_ms']:>9.2f}{r['index_ms']:>9.2f}{r['query_ms']:>9.2f}"
              f"{r['recall_at_5']:>9.3f}{r['memory_mb']:>7.0f}{r['load_s']:>8.1f}")
    at_goal = [r for r in rows if r["entries"] == GOAL_ENTRIES]
    verdict = "not measured (add 100000 to --entries)"
    if at_goal:
        verdict = (f"{'PASS' if at_goal[0]['query_ms'] <= GOAL_MS else 'MISS'}: {at_goal[0]['query_ms']:.2f} ms "
                   f"per query at {GOAL_ENTRIES} entries (brute force {at_goal[0]['exact_ms']:.2f} ms)")
    print(f"goal <= {GOAL_MS:.0f} ms per query at {GOAL_ENTRIES} entries: {verdict}")
    report = {"data": how, "queries": args.queries, "rows": rows, "goal_ms": GOAL_MS, "verdict": verdict}
    from cadenet_evaluation.results import write_json_and_figure

    json_path, png_path = write_json_and_figure(args.output, "benchmark_knn", report,
                                                figure_of(rows, f"SED query time ({how})"))
    print(f"wrote {json_path} and {png_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
