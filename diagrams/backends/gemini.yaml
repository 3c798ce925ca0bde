# Gemini, native API (generateContent). Key: export GEMINI_API_KEY=...
# The zero-shot default (`showharness sim --policy vlm` without --backend): the
# paper's Gemini-3.1 Pro at medium thinking effort (Sec. 4, "VLM agents and harness").
# Gemini 2.5 models get a thinkingBudget, Gemini 3 models a thinkingLevel.
provider: gemini
base_url: https://generativelanguage.googleapis.com/v1beta
model: gemini-3.1-pro-preview   # the API's code for Gemini 3.1 Pro
api_key_env: GEMINI_API_KEY
effort: medium         # thinkingLevel medium
image_size: 512        # longest side of each camera frame sent (pixels); null keeps it
jpeg_quality: 90
timeout_s: 120         # the most one attempt may take, connecting to the last byte
max_retries: 4         # on 408/409/425/429/5xx and connection errors, with backoff
max_wait_s: 60         # the longest wait between attempts; a longer Retry-After is cut to it
max_response_bytes: 4000000  # a longer answer body fails the call; nothing of it is kept
max_tokens: 1024       # floor for the answer budget (thinking budget comes on top)
structured_output: true  # decode the answer under the output contract's JSON schema; false if the server lacks it
temperature: null      # null: the provider's default
# Prices in USD per million tokens, for cost_usd in the logs. Fill them in
# from https://ai.google.dev/gemini-api/docs/pricing; null reports the cost as unknown.
price_input_per_mtok: null
price_output_per_mtok: null
