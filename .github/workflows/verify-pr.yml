# The maintainers' verification of a submission pull request (docs/trust.md, "Keys, and the
# maintainers' flow"). pull_request_target: the workflow and the code that runs are the base
# branch's; the pull request's commit is fetched as data and never checked out.
name: verify-pr
on:
  pull_request_target:
    paths: ["leaderboard/**"]
permissions:
  contents: read
jobs:
  verify:
    runs-on: ubuntu-latest
    timeout-minutes: 360
    steps:
      - name: Check out the base (trusted code)
        uses: actions/checkout@v4
        with:
          ref: ${{ github.event.pull_request.base.sha }}
          fetch-depth: 0
          persist-credentials: false
      - name: Fetch the pull request's commit as data
        run: git fetch --no-tags origin "${{ github.event.pull_request.head.sha }}"
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: Verify (every seed of each added submission, signed lines)
        env:
          HGRAIL_BENCH_VERIFIER_KEY: ${{ secrets.HGRAIL_BENCH_VERIFIER_KEY }}
        run: >-
          bash .github/verify-pr.sh
          "${{ github.event.pull_request.base.sha }}"
          "${{ github.event.pull_request.head.sha }}"
      - name: Upload the signed ledger lines
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: ledger-lines
          path: ledger-lines.jsonl
          if-no-files-found: ignore
