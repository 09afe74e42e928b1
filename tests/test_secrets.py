"""Credentials in a location never leave it. A store or run directory given as a URI that
carries credentials (user-info `KEY:SECRET@`, or query parameters such as `secret_key=`) is
opened with them, but no message, progress line or file a command writes (on the bucket, in
the node's cache, beside the command) holds them, and what identifies a store holds none."""

import contextlib
import io
import json
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml
from s3_server import s3_server  # noqa: F401  (the session fixture)

from orchestrator.cli import USER_ERROR, main
from orchestrator.run_storage import CACHE_ENV, RemoteDir
from orchestrator.store.files import printable, redact, store_identity

REPO = Path(__file__).resolve().parent.parent
ACCESS_KEY, SECRET_KEY = "AKIAFAKEUSER", "VERYSECRETVALUE123"
QUERY_SECRET = "QUERYSECRETVALUE456"
SECRETS = (ACCESS_KEY, SECRET_KEY, QUERY_SECRET)
# Budgets small enough for a few seconds a command: the tiny config, three benchmark seeds.
SMALL = "benchmark_seeds: '1-3'\nbenchmark:\n  short_horizon_seeds: 2\n  bootstrap_samples: 200\n"


def with_credentials(uri: str) -> str:
    """`uri` (s3://bucket/...) with the made-up credentials as its user-info (moto accepts any)."""
    return uri.replace("s3://", f"s3://{ACCESS_KEY}:{SECRET_KEY}@", 1)


def masked(uri: str) -> str:
    """What every message and file must show of a URI made by with_credentials."""
    return uri.replace(f"{ACCESS_KEY}:{SECRET_KEY}@", "***@", 1)


def leaks(text: str) -> list[str]:
    return [secret for secret in SECRETS if secret in text]


def bucket_leaks(server, bucket: str) -> dict[str, list[str]]:
    """{object key: the secrets in its name or content} of the bucket; Parquet files are read
    (values and schema metadata), as their pages are compressed."""
    client = server.client()
    found = {}
    for item in client.list_objects_v2(Bucket=bucket).get("Contents", []):
        key = item["Key"]
        body = client.get_object(Bucket=bucket, Key=key)["Body"].read()
        text = key + body.decode("latin-1")
        if key.endswith(".parquet"):
            table = pq.read_table(io.BytesIO(body))
            text += repr(table.schema.metadata) + repr(table.to_pylist())
        if leaks(text):
            found[key] = leaks(text)
    return found


def local_leaks(*roots: Path) -> dict[str, list[str]]:
    """{file: the secrets in its path or content} of every file below `roots`."""
    found = {}
    for root in roots:
        for path in (p for p in root.rglob("*") if p.is_file()):
            text = str(path) + path.read_bytes().decode("latin-1")
            if path.suffix == ".parquet":
                text += repr(pq.read_table(path).to_pylist())
            if leaks(text):
                found[str(path)] = leaks(text)
    return found


def run_cli(argv: list[str]) -> tuple[int, str]:
    """The exit code of `evodemo argv` and everything it printed (stdout and stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue() + err.getvalue()


@pytest.fixture(scope="module")
def place(s3_server, tmp_path_factory):  # noqa: F811
    """A bucket, the node's cache and working directory, and the config arguments of the tiny
    budgets; the commands of this module run there, one after another."""
    root = tmp_path_factory.mktemp("secrets")
    (root / "small.yaml").write_text(SMALL)
    (root / "work").mkdir()
    config = ["--config", str(REPO / "configs/quick.yaml"), "--config", str(REPO / "tests/tiny.yaml")]
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(CACHE_ENV, str(root / "cache"))
        patch.chdir(root / "work")
        yield {
            "bucket": s3_server.create_bucket(),
            "root": root,
            "config": [*config, "--config", str(root / "small.yaml")],
        }


@pytest.fixture(scope="module")
def generated(s3_server, place):  # noqa: F811
    """`evodemo demos generate` into study/demos on the bucket, reached with credentials in the URI."""
    store = with_credentials(s3_server.s3_uri(place["bucket"], "study/demos"))
    code, printed = run_cli(["demos", "generate", *place["config"], "--store", store, "--no-ray"])
    assert code == 0, printed
    return {"store": store, "printed": printed}


@pytest.fixture(scope="module")
def trained(s3_server, place, generated):  # noqa: F811
    """`evodemo train --algo bc` from that store into study/models, both reached with credentials."""
    models = with_credentials(s3_server.s3_uri(place["bucket"], "study/models"))
    argv = ["train", *place["config"], "--algo", "bc", "--store", generated["store"], "--out", models, "--no-ray"]
    code, printed = run_cli(argv)
    assert code == 0, printed
    return {"models": models, "printed": printed}


def everything_written(server, place) -> dict[str, list[str]]:
    return {**bucket_leaks(server, place["bucket"]), **local_leaks(place["root"])}


@pytest.mark.parametrize(
    ("location", "shown"),
    [
        ("runs/quick/demos", "runs/quick/demos"),
        ("/data/user@host/demos", "/data/user@host/demos"),
        (
            "s3://bucket/demos?endpoint_override=127.0.0.1:9000&scheme=http&region=us-east-1",
            "s3://bucket/demos?endpoint_override=127.0.0.1:9000&scheme=http&region=us-east-1",
        ),
        (
            "s3://AKIA:SECRET@bucket/demos?endpoint_override=127.0.0.1:9000&scheme=http&region=us-east-1",
            "s3://***@bucket/demos?endpoint_override=127.0.0.1:9000&scheme=http&region=us-east-1",
        ),
        (
            "s3://bucket/demos?region=eu-west-1&access_key=AKIA&secret_key=SECRET&session_token=TOKEN&scheme=http",
            "s3://bucket/demos?region=eu-west-1&access_key=***&secret_key=***&session_token=***&scheme=http",
        ),
        (
            "gs://bucket/demos?X-Goog-Credential=ID&X-Goog-Signature=SIG&password=PW&sig=S",
            "gs://bucket/demos?X-Goog-Credential=***&X-Goog-Signature=***&password=***&sig=***",
        ),
        ("abfs://account:ACCOUNTKEY@container/demos", "abfs://***@container/demos"),
        ("s3://AKIA:SEC/RET+KEY@bucket/demos", "s3://***@bucket/demos"),  # an unescaped '/' in the secret
        ("hdfs://namenode:8020/runs/a@b", "hdfs://namenode:8020/runs/a@b"),
        ("file:///tmp/demos", "file:///tmp/demos"),
    ],
)
def test_printable_masks_user_info_and_credential_parameters_and_keeps_the_rest_as_written(location, shown):
    assert printable(location) == shown


def test_two_locations_differing_only_in_credentials_are_one_store_with_one_cache():
    plain = "s3://bucket/demos?endpoint_override=127.0.0.1:9000&scheme=http"
    with_user_info = "s3://AKIA:SECRET@bucket/demos?endpoint_override=127.0.0.1:9000&scheme=http"
    with_parameters = "s3://bucket/demos?endpoint_override=127.0.0.1:9000&secret_key=SECRET&scheme=http"
    assert store_identity(with_user_info) == store_identity(with_parameters) == store_identity(plain) == plain
    assert RemoteDir(with_user_info).local == RemoteDir(plain).local
    assert "SECRET" not in str(RemoteDir(with_user_info).local)


def test_redact_masks_the_credentials_of_every_uri_in_a_message():
    message = "cannot open 's3://AKIA:SECRET@bucket/a?scheme=http' nor s3://bucket/b?token=TOKEN, see runs/x"
    assert redact(message) == "cannot open 's3://***@bucket/a?scheme=http' nor s3://bucket/b?token=***, see runs/x"


def test_demos_generate_prints_and_writes_the_store_without_its_credentials(s3_server, place, generated):  # noqa: F811
    assert leaks(generated["printed"]) == []
    assert "store s3://***@" in generated["printed"]
    assert everything_written(s3_server, place) == {}


@pytest.mark.parametrize(
    "command",
    [
        ["demos", "summary"],
        ["demos", "summary", "--json"],
        ["demos", "verify"],
        ["demos", "compact"],
    ],
    ids=" ".join,
)
def test_a_store_command_never_shows_the_credentials_of_its_store(s3_server, place, generated, command):  # noqa: F811
    code, printed = run_cli([*command, "--store", generated["store"]])
    assert code == 0, printed
    assert leaks(printed) == []
    assert everything_written(s3_server, place) == {}


def test_demos_summary_names_the_store_masked(generated):
    code, printed = run_cli(["demos", "summary", "--store", generated["store"], "--json"])
    assert code == 0
    assert json.loads(printed)["store"] == masked(generated["store"])


def test_a_minari_export_names_its_source_store_without_credentials(s3_server, place, generated):  # noqa: F811
    datasets = place["root"] / "datasets"
    argv = ["demos", "export", "--store", generated["store"], "--dataset-id", "sortingplant/secrets-v0"]
    code, printed = run_cli([*argv, "--minari-root", str(datasets)])
    assert code == 0, printed
    assert (datasets / "sortingplant" / "secrets-v0").is_dir()
    assert leaks(printed) == []
    assert everything_written(s3_server, place) == {}


def test_train_records_the_store_by_its_identity_and_writes_no_credentials(s3_server, place, generated, trained):  # noqa: F811
    assert leaks(trained["printed"]) == []
    assert "-> s3://***@" in trained["printed"]
    client = s3_server.client()
    for name in ("demonstrations.json", "metrics.json"):
        body = client.get_object(Bucket=place["bucket"], Key=f"study/models/bc/run-0/{name}")["Body"].read()
        record = json.loads(body)
        store = record["store"] if name == "demonstrations.json" else record["demonstrations"]["store"]
        assert store == s3_server.s3_uri(place["bucket"], "study/demos")  # the URI without credentials
    assert everything_written(s3_server, place) == {}


def test_benchmark_and_report_never_show_the_credentials_of_the_run_directory(s3_server, place, trained):  # noqa: F811
    code, benchmarked = run_cli(["benchmark", *place["config"], "--models", trained["models"], "--no-ray"])
    assert code == 0, benchmarked
    study = with_credentials(s3_server.s3_uri(place["bucket"], "study"))
    code, reported = run_cli(["report", study, *place["config"]])
    assert code == 0, reported
    assert leaks(benchmarked + reported) == []
    assert "report: s3://***@" in reported
    assert everything_written(s3_server, place) == {}


@pytest.mark.slow
def test_a_whole_run_never_shows_or_writes_the_credentials_of_its_run_directory_or_config(s3_server, tmp_path):  # noqa: F811
    bucket = s3_server.create_bucket()
    store = with_credentials(s3_server.s3_uri(bucket, "elsewhere/demos"))
    (tmp_path / "small.yaml").write_text(f"{SMALL}learners:\n  bc: 1\ndemos:\n  store: '{store}'\n")
    (tmp_path / "work").mkdir()
    config = ["--config", str(REPO / "configs/quick.yaml"), "--config", str(REPO / "tests/tiny.yaml")]
    out = with_credentials(s3_server.s3_uri(bucket, "study"))
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(CACHE_ENV, str(tmp_path / "cache"))
        patch.chdir(tmp_path / "work")
        code, printed = run_cli(["run", *config, "--config", str(tmp_path / "small.yaml"), "--out", out, "--no-ray"])
    assert code == 0, printed
    assert leaks(printed) == []
    written = s3_server.client().get_object(Bucket=bucket, Key="study/config.yaml")["Body"].read()
    assert yaml.safe_load(written)["demos"]["store"] == masked(store)
    assert bucket_leaks(s3_server, bucket) == {}
    assert local_leaks(tmp_path / "cache", tmp_path / "work") == {}


def test_compare_names_a_run_directory_without_results_without_its_credentials(s3_server, place):  # noqa: F811
    run_a, run_b = (with_credentials(s3_server.s3_uri(place["bucket"], name)) for name in ("empty-a", "empty-b"))
    code, printed = run_cli(["compare", run_a, run_b])
    assert code == USER_ERROR and "no benchmark results" in printed, printed
    assert leaks(printed) == []


def test_tune_refuses_an_out_uri_with_credentials_before_writing_anything(s3_server, place):  # noqa: F811
    # Ray Tune pickles the filesystem it is given, credentials included, into the study's state.
    out = with_credentials(s3_server.s3_uri(place["bucket"], "tune-ga"))
    config = ["--config", str(REPO / "configs/tune-ga-quick.yaml"), "--config", str(REPO / "tests/tiny.yaml")]
    code, printed = run_cli(["tune", "ga", *config, "--trials", "2", "--out", out])
    assert code == USER_ERROR and "AWS_ACCESS_KEY_ID" in printed, printed
    assert leaks(printed) == []
    assert not [
        k
        for k in s3_server.client().list_objects_v2(Bucket=place["bucket"]).get("Contents", [])
        if k["Key"].startswith("tune-ga")
    ]


@pytest.mark.parametrize(
    ("command", "with_config"),
    [
        (["demos", "generate", "--no-ray", "--store"], True),
        (["demos", "summary", "--store"], False),
        (["train", "--algo", "bc", "--no-ray", "--out"], True),
        (["benchmark", "--no-ray", "--models"], True),
        (["run", "--no-ray", "--out"], True),
        (["report"], True),
    ],
    ids=lambda value: " ".join(value) if isinstance(value, list) else None,
)
@pytest.mark.parametrize("refused", ["a parameter the filesystem refuses", "a bucket that does not exist"])
def test_a_location_that_cannot_be_opened_is_named_without_its_credentials(
    s3_server,  # noqa: F811
    place,
    command,
    with_config,
    refused,
):
    if refused == "a bucket that does not exist":
        location = with_credentials(s3_server.s3_uri("no-such-bucket", "study"))
    else:  # pyarrow's S3 URIs take no credentials as parameters: the location is refused
        location = s3_server.s3_uri(place["bucket"], "refused") + f"&secret_key={QUERY_SECRET}"
    code, printed = run_cli([*command, location, *(place["config"] if with_config else [])])
    assert code == USER_ERROR and printed.startswith("error: "), printed
    assert leaks(printed) == []
    assert everything_written(s3_server, place) == {}
